"""Shared tiny fixtures: a random-weight policy per policy type and a test image."""
import pytest

from intentionvla.model import build_tiny_policy, default_action_stats

from tiny_fixtures import TEXTS


@pytest.fixture(scope="module", params=["intentionvla", "ecot", "action-only", "pi0"])
def policy(request):
    return build_tiny_policy(request.param, TEXTS, vocab_size=512, seed=0).eval()


@pytest.fixture()
def normalizer():
    return default_action_stats()
