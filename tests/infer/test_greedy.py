"""Free greedy decoding with drafts from an earlier chain: the same chain in fewer passes."""
import numpy as np
import pytest

from intentionvla.infer import InferenceEngine
from intentionvla.infer.policy import CheckpointPolicy
from intentionvla.infer.greedy import lookup
from intentionvla.model import build_tiny_policy, default_action_stats

from tiny_fixtures import TEXTS, tiny_composite_backbone

INSTRUCTION = "give me the phone"
BUDGET = 12


def test_lookup_continues_the_longest_matching_suffix():
    source = [5, 6, 7, 8, 9, 6, 7, 1, 2]
    assert lookup([6, 7], source, length=2) == [8, 9]  # [6, 7] twice: the one nearest position 2
    assert lookup([0, 0, 0, 0, 9, 6, 7], source, length=2) == [1, 2]  # nearest position 7
    assert lookup([3, 9, 6], source, length=3) == [7, 1, 2]  # [9, 6] beats [6]'s nearer match
    assert lookup([4, 3], source) == []  # no suffix occurs
    assert lookup([2], source) == []  # only at the end: nothing follows it
    assert lookup([5], []) == []


@pytest.fixture(scope="module", params=["qwen", "composite"])
def engine(request) -> InferenceEngine:
    overrides = {"backbone": tiny_composite_backbone()} if request.param == "composite" else {}
    policy = build_tiny_policy("ecot", TEXTS, vocab_size=512, seed=0, **overrides)
    return InferenceEngine(policy, default_action_stats(), max_reasoning_tokens=BUDGET)


def _same(a, b):
    """Same chain, same stop, and the same actions for the same noise (the rewound cache is
    the cache of the chain alone)."""
    assert a.reasoning_ids == b.reasoning_ids and a.stop_reason == b.stop_reason
    np.testing.assert_allclose(a.actions, b.actions, atol=1e-4)


def test_a_draft_changes_the_passes_not_the_chain(engine, image):
    plain = engine.infer(image, INSTRUCTION, seed=3)
    chain = plain.reasoning_ids
    assert len(chain) == BUDGET and plain.decode_steps == BUDGET - 1  # random weights: the budget, a pass a token
    exact = engine.infer(image, INSTRUCTION, seed=3, draft=chain)
    _same(exact, plain)
    assert exact.decode_steps <= 2  # the whole chain guessed in a pass or two
    half = chain[:BUDGET // 2] + [(t + 1) % 512 for t in chain[BUDGET // 2:]]  # right, then wrong
    partly = engine.infer(image, INSTRUCTION, seed=3, draft=half)
    _same(partly, plain)
    assert partly.decode_steps < plain.decode_steps
    wrong = engine.infer(image, INSTRUCTION, seed=3, draft=[(t + 7) % 512 for t in chain])
    _same(wrong, plain)


def test_a_draft_respects_a_short_budget_and_the_vocabulary(engine, image):
    chain = engine.infer(image, INSTRUCTION, seed=0).reasoning_ids
    short = InferenceEngine(engine.policy, default_action_stats(), max_reasoning_tokens=3)
    a, b = short.infer(image, INSTRUCTION, seed=0), short.infer(image, INSTRUCTION, seed=0, draft=chain)
    _same(b, a)
    assert b.reasoning_ids == chain[:3] and b.stop_reason == "max_tokens"
    among = InferenceEngine(engine.policy, default_action_stats(), max_reasoning_tokens=BUDGET,
                            reasoning_vocabulary=sorted(set(chain)))  # argmax over the chain's tokens
    _same(among.infer(image, INSTRUCTION, seed=0, draft=chain), among.infer(image, INSTRUCTION, seed=0))


def test_the_policy_drafts_from_its_previous_chain_within_an_episode(engine, image):
    policy = CheckpointPolicy(engine)
    observation = {"image": image, "instruction": INSTRUCTION, "seed": 1}
    first, second = policy.infer(observation), policy.infer(observation)
    assert second["reasoning"] == first["reasoning"]
    assert first["decode_steps"] == BUDGET - 1 and second["decode_steps"] <= 2
    policy.reset(0)
    assert policy.infer(observation)["decode_steps"] == BUDGET - 1  # a new episode starts without one
    undrafted = CheckpointPolicy(engine, draft_reasoning=False)
    assert [undrafted.infer(observation)["decode_steps"] for _ in range(2)] == [BUDGET - 1] * 2
