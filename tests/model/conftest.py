"""Shared tiny fixtures: a random-weight policy per policy type and a test image."""
import numpy as np
import pytest

from intentionvla.model import build_tiny_policy, default_action_stats

TEXTS = ["move left to phone", "move forward right to marker", "give me the phone",
         "the user wants the phone, so grasp it and hand it over"] * 5


@pytest.fixture(scope="module")
def image() -> np.ndarray:
    return np.random.default_rng(0).integers(0, 256, (224, 224, 3), dtype=np.uint8)


@pytest.fixture(scope="module", params=["intentionvla", "ecot", "action-only"])
def policy(request):
    return build_tiny_policy(request.param, TEXTS, vocab_size=512, seed=0).eval()


@pytest.fixture()
def normalizer():
    return default_action_stats()
