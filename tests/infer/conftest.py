"""Tiny random-weight policies and engines for the inference tests."""
import numpy as np
import pytest

from intentionvla.infer import InferenceEngine
from intentionvla.model import build_tiny_policy, default_action_stats

TEXTS = ["move left to phone", "move forward right to marker", "give me the phone",
         "the user wants the phone, so grasp it and hand it over"] * 5


@pytest.fixture(scope="module")
def image() -> np.ndarray:
    return np.random.default_rng(0).integers(0, 256, (224, 224, 3), dtype=np.uint8)


@pytest.fixture(scope="module", params=["intentionvla", "ecot", "action-only"])
def engine(request) -> InferenceEngine:
    policy = build_tiny_policy(request.param, TEXTS, vocab_size=512, seed=0)
    return InferenceEngine(policy, default_action_stats(), max_reasoning_tokens=12)
