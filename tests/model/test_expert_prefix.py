"""The backbone's expert_prefix (what pi0's action expert reads), for both families: the
keys and values of a padded batch are those each sample's own KV-cached prefill writes, and
the backbone's rotary embedding at `prefix.start` puts a token where the VLM's own next
token goes; the engine's prefix of a KV cache is the same."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from intentionvla.model import build_tiny_policy
from intentionvla.model.backbone import ExpertPrefix, context_prefix
from intentionvla.model.inputs import collate, encode_prompt

from tiny_fixtures import TEXTS, tiny_composite_backbone

PROMPTS = ("give me the phone", "I want to call my friend, could you pass me the phone please")


@pytest.fixture(scope="module", params=["qwen2.5-vl", "composite"])
def policy(request):
    extra = {"backbone": tiny_composite_backbone()} if request.param == "composite" else {}
    return build_tiny_policy("action-only", TEXTS, vocab_size=512, seed=0, **extra).eval()


def _prompts(policy):
    rng = np.random.default_rng(0)
    images = [rng.integers(0, 256, (64, 64, 3), dtype=np.uint8) for _ in PROMPTS]
    return [encode_prompt(policy.processor, image, text) for image, text in zip(images, PROMPTS)]


def _key_projection(backbone, embeds: torch.Tensor) -> torch.Tensor:
    """Layer 0's keys of input embeddings (B, 1, D), before the rotary embedding: (B, KVH, 1, hd)."""
    lm = backbone.language_model
    layer = lm.layers[0]
    k = layer.self_attn.k_proj(layer.input_layernorm(embeds))
    return k.view(embeds.shape[0], 1, -1, layer.self_attn.head_dim).transpose(1, 2)


def test_the_batched_prefix_is_each_samples_own_and_the_rotary_hook_continues_it(policy):
    backbone = policy.backbone
    prompts = _prompts(policy)
    batch = collate(prompts, [[], []], pad_id=policy.tokenizer.pad_token_id)
    with torch.no_grad():
        prefix, hidden = backbone.expert_prefix(batch)
    lengths = [len(p.input_ids) for p in prompts]
    assert lengths[0] < lengths[1] and prefix.mask.sum(1).tolist() == lengths
    assert prefix.num_layers == len(backbone.language_model.layers) and len(prefix) == 2
    next_token = torch.tensor([policy.tokenizer.encode("phone", add_special_tokens=False)[:1]])  # (1, 1)
    keys = []
    for b, prompt in enumerate(prompts):
        with torch.no_grad():
            ctx, alone = backbone.prefill(prompt.input_ids[None], prompt.pixel_values, prompt.image_grid_thw)
            assert torch.allclose(hidden[b, :lengths[b]], alone[0], atol=1e-4)
            for index, layer in enumerate(ctx.cache.layers):  # padded batch == the sample alone
                k, v = prefix.layer(index)
                assert torch.allclose(k[b, :, :lengths[b]], layer.keys[0], atol=1e-4)
                assert torch.allclose(v[b, :, :lengths[b]], layer.values[0], atol=1e-4)
            cached = context_prefix(ctx)  # the engine's prefix: the same keys, values and start
            assert torch.allclose(cached.kv[0], prefix.kv[b, ..., :lengths[b], :], atol=1e-4)
            assert cached.start.item() == prefix.start[b].item() and cached.mask.all()
            backbone.extend(ctx, backbone.embed(next_token))  # the VLM's own next token
        keys.append(ctx.cache.layers[0].keys[0, :, -1])  # (KVH, hd), rotated at its position
    raw = _key_projection(backbone, backbone.embed(next_token.expand(2, 1)))  # (2, KVH, 1, hd)
    with torch.no_grad():
        _, rotated = backbone.rotate(raw.clone(), raw, prefix.start)  # the position right after
    assert torch.allclose(rotated[:, :, 0], torch.stack(keys), atol=1e-4)
    with torch.no_grad():
        _, elsewhere = backbone.rotate(raw.clone(), raw, prefix.start + 3)
    assert not torch.allclose(elsewhere[:, :, 0], torch.stack(keys), atol=1e-3)  # the position matters


def test_prefixes_of_different_lengths_concatenate_padded_and_index_like_tensors():
    short = ExpertPrefix(torch.ones(1, 2, 2, 1, 3, 4), torch.ones(1, 3, dtype=torch.bool), torch.tensor([[3]]))
    long = ExpertPrefix(torch.full((2, 2, 2, 1, 5, 4), 2.0), torch.ones(2, 5, dtype=torch.bool),
                        torch.tensor([[5], [4]]))
    both = ExpertPrefix.cat([short, long])
    assert both.kv.shape == (3, 2, 2, 1, 5, 4) and both.mask.sum(1).tolist() == [3, 5, 5]
    assert (both.kv[0, ..., 3:, :] == 0).all() and both.start[:, 0].tolist() == [3, 5, 4]
    picked = both[torch.tensor([2, 0])]
    assert picked.start[:, 0].tolist() == [4, 3] and torch.equal(picked.mask[1], both.mask[0])
