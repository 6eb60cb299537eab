"""The KV-cached engine: equivalence with a full forward, decoding stops, I/O checks."""
import numpy as np
import pytest
import torch

from intentionvla.infer import TIMING_KEYS, InferenceEngine
from intentionvla.model import build_tiny_policy, default_action_stats, save_policy
from intentionvla.model.backbone import ExpertPrefix
from intentionvla.model.inputs import collate, encode_prompt, encode_text

from tiny_fixtures import TEXTS, overfit_lm

INSTRUCTION = "give me the phone"


def _full_forward_features(policy, image, reasoning_ids):
    """One forward over [image; prompt; reasoning; queries] (pi0: [image; prompt]), no cache."""
    prompt = encode_prompt(policy.processor, image, policy.user_text(INSTRUCTION))
    slots = 0 if policy.uses_prefix else policy.config.num_queries
    batch = policy.to_device(collate([prompt], [reasoning_ids], policy.tokenizer.pad_token_id, num_queries=slots))
    return policy.action_states(batch)


def _assert_same_condition(cached, full):
    """The expert's condition of the cached pass equals the full forward's."""
    if isinstance(full, ExpertPrefix):  # pi0: keys, values, mask and where the expert's tokens go
        torch.testing.assert_close(cached.kv, full.kv, atol=1e-4, rtol=0)
        assert torch.equal(cached.mask, full.mask) and torch.equal(cached.start, full.start)
    else:
        assert cached.shape == full.shape
        torch.testing.assert_close(cached, full, atol=1e-4, rtol=0)


@pytest.mark.parametrize("given", [None, "move left to phone"])
def test_cached_query_pass_matches_full_forward(engine, image, given):
    out = engine.query_states(image, INSTRUCTION, reasoning=given)
    feats, text, ids = out.features, out.reasoning, out.reasoning_ids
    if not engine.config.uses_reasoning:
        assert ids == [] and text == ""
    elif given is None:
        assert len(ids) == 12  # random weights: the token budget is what stops decoding
    else:
        assert text == given
    full, prompt = _full_forward_features(engine.policy, image, ids)
    if not engine.policy.uses_prefix:
        assert full.shape == (1, engine.config.num_queries, engine.policy.backbone.hidden_size)
    _assert_same_condition(feats, full)
    # the prompt's state from the prefill is the full forward's, and precedes the reasoning
    torch.testing.assert_close(out.prompt_state, prompt, atol=1e-4, rtol=0)
    _, other = _full_forward_features(engine.policy, image, encode_text(engine.policy.processor, "move up to rag"))
    torch.testing.assert_close(other, prompt, atol=1e-5, rtol=0)


def test_result_shapes_timing_and_bounds(engine, image):
    result = engine.infer(image, INSTRUCTION)
    assert result.actions.shape == (16, 7) and result.actions.dtype == np.float32
    stats = engine.normalizer.stats["action"]  # min-max + DDIM clipping keeps actions in range
    assert (result.actions >= stats.min - 1e-6).all() and (result.actions <= stats.max + 1e-6).all()
    assert set(result.timing) == set(TIMING_KEYS) and all(v >= 0 for v in result.timing.values())
    parts = sum(result.timing[k] for k in TIMING_KEYS if k != "total_s")
    assert parts <= result.timing["total_s"] + 1e-6
    expected_stop = "max_tokens" if engine.config.uses_reasoning else "none"
    assert result.stop_reason == expected_stop


def test_seeded_sampling_is_reproducible(engine, image):
    a = engine.infer(image, INSTRUCTION, reasoning="move left to phone", seed=1)
    b = engine.infer(image, INSTRUCTION, reasoning="move left to phone", seed=1)
    c = engine.infer(image, INSTRUCTION, reasoning="move left to phone", seed=2)
    assert np.array_equal(a.actions, b.actions) and not np.array_equal(a.actions, c.actions)
    if engine.config.uses_reasoning:
        assert a.stop_reason == "given" and a.reasoning == "move left to phone"


def test_decoding_stops_at_the_end_token_after_learning_a_reasoning(image):
    """Overfit the tiny VLM on one compact reasoning: greedy decoding reproduces it and stops."""
    torch.manual_seed(0)
    policy = build_tiny_policy("intentionvla", TEXTS, vocab_size=512, seed=0)
    batch = policy.build_lm_batch([image], [policy.user_text(INSTRUCTION)], ["move left to phone"])
    assert overfit_lm(policy, batch, steps=40) < 0.05
    result = InferenceEngine(policy, default_action_stats()).infer(image, INSTRUCTION)
    assert result.reasoning == "move left to phone" and result.stop_reason == "end_token"
    assert result.reasoning_ids == policy.tokenizer("move left to phone", add_special_tokens=False)["input_ids"]
    short = InferenceEngine(policy, default_action_stats(), max_reasoning_tokens=2).infer(image, INSTRUCTION)
    assert len(short.reasoning_ids) == 2 and short.stop_reason == "max_tokens"
    assert "move left to phone".startswith(short.reasoning)


def test_from_checkpoint_matches_in_memory_engine(tmp_path, image):
    policy = build_tiny_policy("intentionvla", TEXTS, vocab_size=512, seed=4, use_state=True)
    save_policy(policy, tmp_path / "ck", default_action_stats())
    state = np.array([0.1, 0.0, 0.2, 0.0, 0.0, 0.0, 1.0], np.float32)
    a = InferenceEngine(policy, default_action_stats(), max_reasoning_tokens=4).infer(image, INSTRUCTION, state, seed=5)
    loaded = InferenceEngine.from_checkpoint(tmp_path / "ck", max_reasoning_tokens=4)
    b = loaded.infer(image, INSTRUCTION, state, seed=5)
    assert a.reasoning_ids == b.reasoning_ids and np.array_equal(a.actions, b.actions)


def test_observation_schema(engine):
    schema = engine.observation_schema
    assert schema["image"]["shape"] == [None, None, 3] and schema["image"]["dtype"] == "uint8"
    assert schema["image"]["min_side"] == 14 and schema["image"]["nominal_shape"] == [224, 224, 3]
    assert schema["state"]["shape"] == [7] and schema["state"]["required"] is False
    assert schema["actions"]["shape"] == [16, 7] and schema["policy_type"] == engine.config.policy_type
    assert "{instruction}" in schema["prompt_template"]


def test_bad_inputs_raise(engine, image):
    with pytest.raises(ValueError, match="uint8"):
        engine.infer(image.astype(np.float32), INSTRUCTION)
    with pytest.raises(ValueError, match=r"\(H, W, 3\)"):
        engine.infer(image[..., 0], INSTRUCTION)
    with pytest.raises(ValueError, match="instruction"):
        engine.infer(image, "  ")
    for small in (image[:3], image[:, :1], image[:13]):  # 1- or 3-px sides would read as channels
        with pytest.raises(ValueError, match=">= 14 px"):
            engine.infer(small, INSTRUCTION)
    with pytest.raises(ValueError, match="aspect ratio"):
        engine.infer(np.zeros((14, 3000, 3), np.uint8), INSTRUCTION)
    assert engine.infer(image[:14, :60], INSTRUCTION).actions.shape == (16, 7)  # any size >= 14 px


def test_state_is_validated_when_used(image):
    policy = build_tiny_policy("action-only", TEXTS, vocab_size=512, use_state=True)
    eng = InferenceEngine(policy, default_action_stats())
    with pytest.raises(ValueError, match="state"):
        eng.infer(image, INSTRUCTION)
    with pytest.raises(ValueError, match="shape"):
        eng.infer(image, INSTRUCTION, np.zeros(6, np.float32))
    with pytest.raises(ValueError, match="NaN"):
        eng.infer(image, INSTRUCTION, np.full(7, np.nan, np.float32))
    assert eng.infer(image, INSTRUCTION, np.zeros(7, np.float32)).actions.shape == (16, 7)


def test_global_seed_replays_unless_the_engine_has_its_own(engine, image):
    torch.manual_seed(3)
    a = engine.infer(image, INSTRUCTION, reasoning="move left to phone").actions
    torch.manual_seed(3)
    b = engine.infer(image, INSTRUCTION, reasoning="move left to phone").actions
    assert np.array_equal(a, b)
    own = InferenceEngine(engine.policy, engine.normalizer, seed=0)
    first = own.infer(image, INSTRUCTION, reasoning="x").actions
    assert not np.array_equal(first, own.infer(image, INSTRUCTION, reasoning="x").actions)  # generator advances


def test_constrained_decoding_yields_a_listed_phrase(image):
    from intentionvla.core.grammar import compact_phrases, is_compact

    phrases = compact_phrases(["phone", "marker"])
    assert len(phrases) == 2 * 27 and all(is_compact(p) for p in phrases)
    policy = build_tiny_policy("intentionvla", TEXTS, vocab_size=512, seed=0, reasoning_choices=phrases)
    engine = InferenceEngine(policy, default_action_stats())  # choices come from the config
    for seed in range(3):
        result = engine.infer(np.roll(image, 40 * seed, axis=1), f"hand me the thing {seed}", seed=seed)
        assert result.reasoning in phrases and result.stop_reason == "end_token"
    full, _ = _full_forward_features(policy, image, engine.query_states(image, INSTRUCTION).reasoning_ids)
    torch.testing.assert_close(engine.query_states(image, INSTRUCTION).features, full, atol=1e-4, rtol=0)


def test_relative_policy_returns_world_targets_and_needs_the_state(image):
    """A "relative" action-space policy places its chunk around the gripper it is given."""
    policy = build_tiny_policy("action-only", TEXTS, vocab_size=512, action_space="relative")
    eng = InferenceEngine(policy, default_action_stats())
    assert eng.observation_schema["state"]["required"]
    assert eng.observation_schema["actions"]["action_space"] == "relative"
    with pytest.raises(ValueError, match="relative to the gripper"):
        eng.infer(image, INSTRUCTION)
    state = np.array([0.3, -0.1, 0.12, 0, 0, 0.2, 1], np.float32)
    far = state.copy()
    far[:3] += 0.2
    a = eng.infer(image, INSTRUCTION, state, seed=0)
    b = eng.infer(image, INSTRUCTION, far, seed=0)
    assert a.chunk.targets.shape == (16, 3) and a.actions.shape == (16, 7)
    np.testing.assert_allclose(b.chunk.targets - a.chunk.targets, 0.2, atol=1e-6)  # targets follow the gripper
    np.testing.assert_allclose(b.actions[:, 3:], a.actions[:, 3:])
    deltas = a.chunk.actions  # the open-loop deltas that reach the targets
    np.testing.assert_allclose(np.cumsum(deltas[:, :3], 0) + state[:3], a.chunk.targets, atol=1e-6)
    assert a.chunk.normalized.shape == (16, 7)  # the model's chunk, before un-normalization
    with pytest.raises(ValueError, match="action_space"):
        build_tiny_policy("action-only", TEXTS, vocab_size=512, action_space="joint")


def test_one_chunk_from_the_engine_through_the_policy_to_the_executor(engine, image):
    """The engine builds the chunk once (the model's normalized chunk, the per-step actions);
    the policy's reply carries that value and the chunk executor executes it as is."""
    from intentionvla.eval.execution import ActionScheduler
    from intentionvla.infer.policy import CheckpointPolicy

    state = np.array([0.3, -0.1, 0.12, 0, 0, 0.2, 1], np.float32)
    reply = CheckpointPolicy(engine).infer({"image": image, "instruction": INSTRUCTION, "state": state, "seed": 0})
    chunk = reply["chunk"]
    assert chunk.targets is None and chunk.actions.shape == chunk.normalized.shape == (16, 7)
    assert "actions" not in reply and "targets" not in reply  # the chunk is the reply's one form
    raw = engine.normalizer.unnormalize("action", chunk.normalized)  # the gripper is snapped after this
    np.testing.assert_allclose(raw[:, :6], chunk.actions[:, :6], atol=1e-6)
    scheduler = ActionScheduler()
    assert scheduler.add_reply(0, reply)["chunk"] is chunk
    np.testing.assert_array_equal(scheduler.action(3), chunk.actions[3])
