"""Grammar-constrained decoding with jump-forward: always in the grammar, equal to greedy on
a trained model, few forward passes, and a multi-token cache extension that is exact."""
import numpy as np
import pytest
import torch

from intentionvla.core.grammar import compact_phrases, is_compact, named_pair, pair_phrase, paired_phrases
from intentionvla.infer import InferenceEngine
from intentionvla.infer.constrained import PhraseConstraint
from intentionvla.model import build_tiny_policy, default_action_stats, save_policy
from intentionvla.model.inputs import encode_prompt

from tiny_fixtures import TEXTS, overfit_lm

OBJECTS = ["phone", "cup", "pencil_box", "hand", "marker"]
PHRASES = compact_phrases(OBJECTS)
PAIRED = paired_phrases(OBJECTS)  # what an engine given reasoning_objects decodes: the pair, then the phrase
INSTRUCTION = "I need to call my mom"


class ForwardCounter:
    """Counts forward passes of the backbone (a real forward hook, not a stub)."""

    def __init__(self, module: torch.nn.Module):
        self.calls = 0
        module.register_forward_hook(self._hook)

    def _hook(self, *_):
        self.calls += 1


@pytest.fixture(scope="module")
def policy():
    return build_tiny_policy("intentionvla", TEXTS + PAIRED, vocab_size=512, seed=1)


def _images(n: int) -> list[np.ndarray]:
    rng = np.random.default_rng(7)
    return [rng.integers(0, 256, (96, 128, 3), dtype=np.uint8) for _ in range(n)]


def test_compact_phrases_follow_the_annotation_grammar():
    assert len(PHRASES) == len(OBJECTS) * 27 and len(set(PHRASES)) == len(PHRASES)
    assert all(is_compact(p) for p in PHRASES)
    assert "move forward left up to pencil box" in PHRASES and "stay at hand" in PHRASES
    with pytest.raises(ValueError, match="object name"):
        compact_phrases([])


def test_paired_phrases_lead_each_phrase_by_two_distinct_objects():
    assert len(PAIRED) == len(OBJECTS) * (len(OBJECTS) - 1) * 2 * 27 and len(set(PAIRED)) == len(PAIRED)
    assert "marker to pencil box: move forward left up to pencil box" in PAIRED
    assert all(named_pair(p) and is_compact(pair_phrase(p)) for p in PAIRED)
    assert named_pair("move left to phone") is None and named_pair("phone to hand: fly away") is None
    with pytest.raises(ValueError, match="two or more objects"):
        paired_phrases(["phone"])


def test_random_model_always_decodes_a_phrase_in_few_steps(policy):
    engine = InferenceEngine(policy, default_action_stats(), reasoning_objects=OBJECTS)
    assert engine.constrained and engine.constraint.num_phrases == len(PAIRED)
    bound = engine.constraint.max_decode_steps
    assert bound < engine.constraint.max_phrase_tokens  # forced tokens cost no model step
    counter = ForwardCounter(policy.backbone)
    for k, image in enumerate(_images(4)):
        counter.calls = 0
        result = engine.infer(image, f"{INSTRUCTION} {k}", seed=k)
        assert result.reasoning in PAIRED and named_pair(result.reasoning) is not None
        assert result.stop_reason == "end_token" and result.decode_steps <= bound
        assert counter.calls == 1 + result.decode_steps + 1  # prefill, decode steps, query pass
        assert result.decode_steps < len(result.reasoning_ids)


def test_constrained_equals_greedy_on_a_trained_model(policy):
    """Overfit stage 1 on two frames: constrained decoding returns greedy's text, cheaper."""
    images, targets = _images(2), ["marker to pencil box: move forward left up to pencil box", "cup to hand: stay at cup"]
    trained = build_tiny_policy("intentionvla", TEXTS + PAIRED, vocab_size=512, seed=1)
    batch = trained.build_lm_batch(images, [trained.user_text(INSTRUCTION)] * 2, targets)
    torch.manual_seed(0)
    assert overfit_lm(trained, batch, steps=60) < 0.05
    constrained = InferenceEngine(trained, default_action_stats(), reasoning_objects=OBJECTS)
    free = InferenceEngine(trained, default_action_stats(), reasoning_objects=OBJECTS, constrained=False)
    for image, target in zip(images, targets):
        a, b = constrained.infer(image, INSTRUCTION, seed=0), free.infer(image, INSTRUCTION, seed=0)
        assert a.reasoning == b.reasoning == target and a.reasoning_ids == b.reasoning_ids
        assert a.stop_reason == b.stop_reason == "end_token"
        assert b.decode_steps == len(b.reasoning_ids) and a.decode_steps < b.decode_steps
        np.testing.assert_allclose(a.actions, b.actions, atol=1e-5)  # same reasoning, same cache


def test_multi_token_extension_matches_one_token_at_a_time(policy):
    image = _images(1)[0]
    prompt = encode_prompt(policy.processor, image, policy.user_text(INSTRUCTION))
    ids = policy.tokenizer("move forward left up to pencil box", add_special_tokens=False)["input_ids"]
    queries, backbone = policy.queries[None], policy.backbone
    with torch.inference_mode():
        one_pass, _ = policy.prefill(prompt, [])
        hidden_all = backbone.extend(one_pass, policy.embed_ids(ids))  # (1, T, D) in one pass
        feats_all = backbone.extend(one_pass, queries)
        stepwise, _ = policy.prefill(prompt, [])
        hidden_each = torch.cat([backbone.extend(stepwise, policy.embed_ids([t])) for t in ids], dim=1)
        feats_each = backbone.extend(stepwise, queries)
    assert one_pass.next_index == stepwise.next_index
    torch.testing.assert_close(hidden_all, hidden_each, atol=1e-5, rtol=0)
    torch.testing.assert_close(feats_all, feats_each, atol=1e-5, rtol=0)
    for layer_a, layer_b in zip(one_pass.cache.layers, stepwise.cache.layers):
        torch.testing.assert_close(layer_a.keys, layer_b.keys, atol=1e-5, rtol=0)


def test_trie_decode_steps_only_at_branches(policy):
    """Phrases sharing all but their last word: one model step, at the fork."""
    end = policy.tokenizer.convert_tokens_to_ids("<|im_end|>")
    trie = PhraseConstraint(["move left to cup", "move left to hand"], policy.tokenizer, end)
    assert trie.max_decode_steps == 1
    engine = InferenceEngine(policy, default_action_stats(), reasoning_choices=["move left to cup",
                                                                                "move left to hand"])
    result = engine.infer(_images(1)[0], INSTRUCTION, seed=0)
    assert result.reasoning in ("move left to cup", "move left to hand") and result.decode_steps == 1
    single = InferenceEngine(policy, default_action_stats(), reasoning_choices=["stay at cup"])
    forced = single.infer(_images(1)[0], INSTRUCTION, seed=0)
    assert forced.reasoning == "stay at cup" and forced.decode_steps == 0  # no model step at all


def test_defaults_flags_and_errors(policy, tmp_path):
    stats = default_action_stats()
    assert not InferenceEngine(policy, stats).constrained  # no grammar: free greedy, as before
    assert not InferenceEngine(policy, stats, reasoning_objects=OBJECTS, constrained=False).constrained
    ecot = build_tiny_policy("ecot", TEXTS, vocab_size=512)
    assert not InferenceEngine(ecot, stats, reasoning_objects=OBJECTS).constrained  # ECoT stays free
    with pytest.raises(ValueError, match="grammar"):
        InferenceEngine(policy, stats, constrained=True)
    with pytest.raises(ValueError, match="not both"):
        InferenceEngine(policy, stats, reasoning_choices=PHRASES, reasoning_objects=OBJECTS)
    with pytest.raises(ValueError, match="shorter than the longest"):
        InferenceEngine(policy, stats, reasoning_objects=OBJECTS, max_reasoning_tokens=2)
    engine = InferenceEngine(policy, stats, reasoning_objects=OBJECTS)
    assert engine.observation_schema["max_reasoning_tokens"] == engine.constraint.max_phrase_tokens
    save_policy(policy, tmp_path / "ck", stats, {"reasoning_objects": OBJECTS, "reasoning_grammar": "paired"})
    loaded = InferenceEngine.from_checkpoint(tmp_path / "ck")
    assert loaded.constrained and loaded.constraint.num_phrases == len(PAIRED)
    save_policy(policy, tmp_path / "old", stats, {"reasoning_objects": OBJECTS})  # trained before the pair
    assert InferenceEngine.from_checkpoint(tmp_path / "old").constraint.num_phrases == len(PHRASES)
    assert not InferenceEngine.from_checkpoint(tmp_path / "ck", constrained=False).constrained


def test_free_decoding_under_a_vocabulary_reads_only_its_rows(tmp_path):
    """ECoT's free decoding with a reasoning vocabulary: every token the whole vocabulary
    allows is the free argmax (the same decode), a few tokens confine it to them, and the
    logits of the vocabulary are the full logits' entries."""
    ecot = build_tiny_policy("ecot", TEXTS, vocab_size=512, seed=3)
    stats, image = default_action_stats(), _images(1)[0]
    free = InferenceEngine(ecot, stats, max_reasoning_tokens=12).infer(image, INSTRUCTION, seed=0)
    everything = InferenceEngine(ecot, stats, max_reasoning_tokens=12,
                                 reasoning_vocabulary=list(range(len(ecot.tokenizer))))
    assert everything.infer(image, INSTRUCTION, seed=0).reasoning_ids == free.reasoning_ids
    allowed = sorted(set(free.reasoning_ids))[:2] + [5, 9]  # not the free argmax at every step
    narrow = InferenceEngine(ecot, stats, max_reasoning_tokens=12, reasoning_vocabulary=allowed)
    decoded = narrow.infer(image, INSTRUCTION, seed=0)
    assert decoded.reasoning_ids and set(decoded.reasoning_ids) <= set(allowed)
    assert decoded.reasoning_ids != free.reasoning_ids
    prompt = encode_prompt(ecot.processor, image, ecot.user_text(INSTRUCTION))
    with torch.inference_mode():
        ctx, _ = ecot.prefill(prompt, [])
        full = ecot.feed(ctx, [7])
        ctx, _ = ecot.prefill(prompt, [])
        some = ecot.feed(ctx, [7], narrow.vocabulary)
    assert torch.allclose(some, full[narrow.vocabulary], atol=1e-5)
    with pytest.raises(ValueError, match="outside this tokenizer"):
        InferenceEngine(ecot, stats, reasoning_vocabulary=[len(ecot.tokenizer) + 3])
    save_policy(ecot, tmp_path / "ck", stats, {"reasoning_vocabulary": allowed})
    assert InferenceEngine.from_checkpoint(tmp_path / "ck").vocabulary.tolist() == narrow.vocabulary.tolist()
