"""Tiny random-weight policies and engines for the inference tests."""
import pytest

from intentionvla.infer import InferenceEngine
from intentionvla.model import build_tiny_policy, default_action_stats

from tiny_fixtures import TEXTS


@pytest.fixture(scope="module", params=["intentionvla", "ecot", "action-only"])
def engine(request) -> InferenceEngine:
    policy = build_tiny_policy(request.param, TEXTS, vocab_size=512, seed=0)
    return InferenceEngine(policy, default_action_stats(), max_reasoning_tokens=12)
