"""Tiny random-weight policies and engines for the inference tests: the four policy
types on the tiny Qwen2.5-VL, and IntentionVLA and pi0 on a random composite (CNN + Llama)
backbone, so every engine test also runs on the second backbone family."""
import pytest

from intentionvla.infer import InferenceEngine
from intentionvla.model import build_tiny_policy, default_action_stats

from tiny_fixtures import TEXTS, tiny_composite_backbone


@pytest.fixture(scope="module", params=["intentionvla", "ecot", "action-only", "pi0", "intentionvla/composite", "pi0/composite"])
def engine(request) -> InferenceEngine:
    policy_type, _, family = request.param.partition("/")
    overrides = {"backbone": tiny_composite_backbone()} if family else {}
    policy = build_tiny_policy(policy_type, TEXTS, vocab_size=512, seed=0, **overrides)
    return InferenceEngine(policy, default_action_stats(), max_reasoning_tokens=12)
