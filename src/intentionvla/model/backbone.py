"""The backbone interface, and its Qwen2.5-VL family (every size).

Every backbone family (this one; the composite CNN + Llama of model.composite) gives the
policy the same methods, and owns its positions and KV cache, so the policy and the
inference engine work with any family:

    embed(ids (B, L)) -> (B, L, D) input embeddings;  token_embeddings: the nn.Embedding
        it reads (the LM head's weight too where the two are tied)
    batch_hidden(embeds, batch) -> final hidden states (B, L, D) of a right-padded batch
    prefill(input_ids (1, L), pixel_values, image_grid_thw) -> (KVContext, hidden (1, L, D))
    extend(ctx, embeds (1, T, D)) -> hidden (1, T, D)   (the cache grows by T)
    logits(hidden, vocab=None) -> (..., V), or (..., K) over the token ids vocab (K,) only;
        save_pretrained(dir);  hidden_size, dtype, image_token_id
    expert_prefix(batch) -> (ExpertPrefix, hidden (B, L, D)): per layer the keys and values
        of a right-padded [image; prompt] batch, its mask and where the text after it goes
        (what pi0's action expert attends to, model.pi0_expert);
        context_prefix(ctx): the same of a prefilled KV cache;  rotate(q, k, positions):
        the family's rotary embedding at text positions;  attention_layout
    frozen_prefixes / adapter_prefixes: parameters never trained / trained beside LoRA

Qwen2.5-VL positions are explicit (nanoVLM style) so that a KV-cached continuation gets
the same M-RoPE positions as a full forward: after the image, a text token at sequence
index i has M-RoPE position i + delta on all three axes.
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import torch
from torch import nn
from torch.nn import functional as F
from transformers import DynamicCache, PreTrainedTokenizerBase, Qwen2_5_VLConfig, Qwen2_5_VLForConditionalGeneration

from .configuration_intentionvla import BackboneConfig
from .processor import MERGE_SIZE, PATCH_SIZE
from .tokenizer import IM_END, IM_START, IMAGE_PAD, PAD_TOKEN, VIDEO_PAD, VISION_END, VISION_START

TORCH_DTYPES = {"float32": torch.float32, "bfloat16": torch.bfloat16, "float16": torch.float16}


@dataclass
class KVContext:
    """A KV cache and where the next token goes."""

    cache: DynamicCache
    next_index: int  # sequence index of the next token to feed
    rope_delta: int = 0  # Qwen2.5-VL: M-RoPE position = sequence index + rope_delta (text after the image)
    prompt_state: torch.Tensor | None = None  # (1, D) fp32: the prompt's state (policy.prefill; the mean of its text tokens')

    def rewind(self, n: int) -> None:
        """Drop the last n fed tokens from the cache (a rejected draft)."""
        if not 0 <= n <= self.next_index:
            raise ValueError(f"cannot rewind {n} tokens of a cache holding {self.next_index}")
        if n:
            self.next_index -= n
            self.cache.crop(-n)  # transformers 5: a negative count removes that many


@dataclass
class ExpertPrefix:
    """What pi0's action expert reads of the VLM (model.pi0_expert). Indexing picks samples
    (`prefix[idx]`), as a tensor's does, so a cache of prefixes batches like one of features."""

    kv: torch.Tensor  # (B, layers, 2, KV heads, L, head dim): each layer's keys and values, RoPE applied
    mask: torch.Tensor  # (B, L) bool, the valid (non-pad) prefix tokens
    start: torch.Tensor  # (B, 1) long: the RoPE position of the first text token after each prefix

    def layer(self, index: int) -> tuple[torch.Tensor, torch.Tensor]:
        """Layer `index`'s keys and values (B, KV heads, L, head dim)."""
        return self.kv[:, index, 0], self.kv[:, index, 1]

    @property
    def num_layers(self) -> int:
        return self.kv.shape[1]

    def __getitem__(self, index) -> ExpertPrefix:
        return ExpertPrefix(self.kv[index], self.mask[index], self.start[index])

    def __len__(self) -> int:
        return self.kv.shape[0]

    def to(self, device: torch.device | str | None = None, dtype: torch.dtype | None = None) -> ExpertPrefix:
        """On `device`, the keys and values in `dtype` (mask and positions keep theirs)."""
        return ExpertPrefix(self.kv.to(device, dtype), self.mask.to(device), self.start.to(device))

    @classmethod
    def from_cache(cls, cache: DynamicCache, mask: torch.Tensor, start: torch.Tensor) -> ExpertPrefix:
        """A filled transformers cache (B, KV heads, L, head dim per layer) + mask + start."""
        kv = torch.stack([torch.stack([layer.keys, layer.values], 1) for layer in cache.layers], 1)
        return cls(kv, mask.bool(), start.long())

    @classmethod
    def cat(cls, parts: list[ExpertPrefix]) -> ExpertPrefix:
        """Concatenate along the batch, right-padding shorter prefixes (masked out)."""
        length = max(p.kv.shape[-2] for p in parts)

        def pad(p: ExpertPrefix) -> ExpertPrefix:
            extra = length - p.kv.shape[-2]
            return ExpertPrefix(nn.functional.pad(p.kv, (0, 0, 0, extra)), nn.functional.pad(p.mask, (0, extra)),
                                p.start) if extra else p

        padded = [pad(p) for p in parts]
        return cls(*(torch.cat([getattr(p, k) for p in padded]) for k in ("kv", "mask", "start")))


def attention_layout(language_model: nn.Module) -> tuple[int, int, int, int]:
    """A decoder stack's (layers, attention heads, KV heads, head width): the layout pi0's
    action expert copies."""
    cfg = language_model.config
    head_dim = getattr(cfg, "head_dim", None) or cfg.hidden_size // cfg.num_attention_heads
    return len(language_model.layers), cfg.num_attention_heads, cfg.num_key_value_heads, head_dim


def rotate_with(rotary_emb: nn.Module, apply: Callable, q: torch.Tensor, k: torch.Tensor,
                positions: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """A family's rotary embedding module and its apply function on queries and keys at
    positions (B, T) -> rotated (q, k)."""
    cos, sin = rotary_emb(q, positions)
    return apply(q, k, cos.to(q.dtype), sin.to(q.dtype))


def head_logits(head: nn.Linear, hidden: torch.Tensor, vocab: torch.Tensor | None = None) -> torch.Tensor:
    """A family's LM head on hidden states (..., D) -> logits (..., V), or with `vocab`
    (K,) token ids the logits of those tokens only (..., K): the head's rows for them,
    so a decode step reads K rows of the head instead of V (at one token the head is a
    matrix-vector product bound by reading its weights)."""
    if vocab is None:
        return head(hidden)
    return F.linear(hidden, head.weight.index_select(0, vocab),
                    None if head.bias is None else head.bias.index_select(0, vocab))


def context_prefix(ctx: KVContext) -> ExpertPrefix:
    """A prefilled single-sample KV cache (the inference engine's) as pi0's prefix."""
    kv = ctx.cache.layers[0].keys
    mask = torch.ones(1, ctx.next_index, dtype=torch.bool, device=kv.device)
    start = torch.tensor([[ctx.next_index + ctx.rope_delta]], device=kv.device)
    return ExpertPrefix.from_cache(ctx.cache, mask, start)


class QwenVLBackbone(nn.Module):
    """Qwen2.5-VL with explicit positions and cache; `hf` is the transformers model."""

    family = "qwen2.5-vl"
    frozen_prefixes: tuple[str, ...] = ()
    adapter_prefixes: tuple[str, ...] = ()

    def __init__(self, hf: Qwen2_5_VLForConditionalGeneration):
        super().__init__()
        self.hf = hf

    @property
    def language_model(self) -> nn.Module:
        """The decoder stack LoRA adapts."""
        return self.hf.model.language_model

    @property
    def hidden_size(self) -> int:
        return self.hf.config.text_config.hidden_size

    @property
    def image_token_id(self) -> int:
        return self.hf.config.image_token_id

    @property
    def dtype(self) -> torch.dtype:
        return self.token_embeddings.weight.dtype

    @property
    def token_embeddings(self) -> nn.Embedding:
        return self.hf.model.get_input_embeddings()

    def embed(self, input_ids: torch.Tensor) -> torch.Tensor:
        """(B, L) token ids -> (B, L, D) input embeddings."""
        return self.token_embeddings(input_ids)

    def rope_positions(
        self,
        input_ids: torch.Tensor,  # (B, L)
        image_grid_thw: torch.Tensor,  # (num_images, 3)
        attention_mask: torch.Tensor | None = None,  # (B, L), 1 = real token
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """M-RoPE positions (3, B, L) and per-sample text offset delta (B, 1)."""
        mm_token_type_ids = (input_ids == self.image_token_id).int()
        return self.hf.model.get_rope_index(
            input_ids, mm_token_type_ids, image_grid_thw=image_grid_thw, attention_mask=attention_mask
        )

    def forward(
        self,
        inputs_embeds: torch.Tensor,  # (B, L, D); image placeholders are overwritten
        position_ids: torch.Tensor,  # (3, B, L)
        input_ids: torch.Tensor | None = None,  # (B, L), needed only with pixel_values
        pixel_values: torch.Tensor | None = None,  # (num_patches, 3*2*14*14)
        image_grid_thw: torch.Tensor | None = None,  # (num_images, 3)
        attention_mask: torch.Tensor | None = None,  # (B, past + L)
        cache: DynamicCache | None = None,
    ) -> torch.Tensor:
        """Final (normed) hidden states (B, L, D); `cache`, if given, is extended in place."""
        out = self.hf.model(
            input_ids=input_ids,
            inputs_embeds=inputs_embeds,
            pixel_values=pixel_values,
            image_grid_thw=image_grid_thw,
            position_ids=position_ids,
            attention_mask=attention_mask,
            cache=cache,
            use_cache=cache is not None,
        )
        return out.last_hidden_state

    def logits(self, hidden: torch.Tensor, vocab: torch.Tensor | None = None) -> torch.Tensor:
        """(..., D) hidden states -> (..., V) next-token logits (or (..., K) of `vocab`'s K ids)."""
        return head_logits(self.hf.lm_head, hidden, vocab)

    def new_cache(self) -> DynamicCache:
        return DynamicCache(config=self.hf.config.text_config)

    def batch_hidden(self, embeds: torch.Tensor, batch: dict[str, torch.Tensor]) -> torch.Tensor:
        """Full forward over a right-padded batch (input_ids, attention_mask, pixel_values,
        image_grid_thw) with `embeds` (B, L, D) as the input embeddings -> (B, L, D)."""
        ids = batch["input_ids"]
        positions, _ = self.rope_positions(ids, batch["image_grid_thw"], batch["attention_mask"])
        return self(embeds, positions, input_ids=ids, pixel_values=batch["pixel_values"],
                    image_grid_thw=batch["image_grid_thw"], attention_mask=batch["attention_mask"])

    def prefill(self, input_ids: torch.Tensor, pixel_values: torch.Tensor,
                image_grid_thw: torch.Tensor) -> tuple[KVContext, torch.Tensor]:
        """Vision encoder + [prompt; tail] (1, L) into a fresh cache -> (context, hidden (1, L, D))."""
        positions, delta = self.rope_positions(input_ids, image_grid_thw)  # (3, 1, L), (1, 1)
        cache = self.new_cache()
        hidden = self(self.embed(input_ids), positions, input_ids=input_ids, pixel_values=pixel_values,
                      image_grid_thw=image_grid_thw, cache=cache)  # (1, L, D)
        return KVContext(cache, input_ids.shape[1], int(delta[0, 0])), hidden

    def extend(self, ctx: KVContext, embeds: torch.Tensor) -> torch.Tensor:
        """Feed embeds (1, T, D) after the cached tokens in one pass -> hidden (1, T, D);
        the cache grows by T (text M-RoPE positions: sequence index + delta on all axes)."""
        t = embeds.shape[1]
        pos = torch.arange(ctx.next_index, ctx.next_index + t, device=embeds.device) + ctx.rope_delta
        hidden = self(embeds, pos.view(1, 1, t).expand(3, 1, t), cache=ctx.cache)
        ctx.next_index += t
        return hidden

    def expert_prefix(self, batch: dict[str, torch.Tensor]) -> tuple[ExpertPrefix, torch.Tensor]:
        """A right-padded [image; prompt] batch (input_ids, attention_mask, pixel_values,
        image_grid_thw) -> its prefix (text after it at M-RoPE position length + delta)
        and final hidden states (B, L, D)."""
        ids, mask = batch["input_ids"], batch["attention_mask"]
        positions, delta = self.rope_positions(ids, batch["image_grid_thw"], mask)  # (3, B, L), (B, 1)
        cache = self.new_cache()
        hidden = self(self.embed(ids), positions, input_ids=ids, pixel_values=batch["pixel_values"],
                      image_grid_thw=batch["image_grid_thw"], attention_mask=mask, cache=cache)
        start = mask.sum(1, keepdim=True) + delta.to(ids.device)
        return ExpertPrefix.from_cache(cache, mask, start), hidden

    def rotate(self, q: torch.Tensor, k: torch.Tensor, positions: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Queries and keys (B, heads, T, hd) rotated at text M-RoPE positions (B, T)."""
        from transformers.models.qwen2_5_vl.modeling_qwen2_5_vl import apply_rotary_pos_emb

        return rotate_with(self.hf.model.language_model.rotary_emb, apply_rotary_pos_emb, q, k, positions)

    def save_pretrained(self, path: str, max_shard_size: str = "2GB") -> None:
        self.hf.save_pretrained(str(path), max_shard_size=max_shard_size)


ATTN_IMPLEMENTATION = "sdpa"  # transformers' attention, for every backbone
TINY_ROPE_THETA = 10000.0


def tiny_shape(hidden_size: int, num_layers: int) -> dict[str, int]:
    """The tiny Qwen2.5-VL's shape from its two settings: heads of 64 (32 at width 64) sharing
    KV heads in pairs, an MLP twice the width, and a vision tower of half the LM's width and
    depth (its last block with full attention). 256 x 4 -> 4 heads, 2 KV heads, a 2-block
    tower of width 128; 64 x 2 -> 2 heads, 1 KV head, a 1-block tower of width 32."""
    heads = max(2, hidden_size // 64)
    return dict(heads=heads, kv_heads=heads // 2, head_dim=hidden_size // heads, intermediate=2 * hidden_size,
                vision_depth=max(1, num_layers // 2), vision_hidden=hidden_size // 2,
                vision_heads=max(1, heads // 2))


def mrope_section(head_dim: int) -> list[int]:
    """M-RoPE's (temporal, height, width) split of head_dim/2 rotary pairs, height = width
    (64 -> [8, 12, 12], Qwen2.5-VL's proportions)."""
    half = head_dim // 2
    side = (half - half // 4) // 2
    return [half - 2 * side, side, side]


def tiny_hf_config(config: BackboneConfig, tokenizer: PreTrainedTokenizerBase) -> Qwen2_5_VLConfig:
    """The `tiny` Qwen2.5-VL architecture, with special-token ids taken from `tokenizer`."""
    spec = config.tiny
    shape = tiny_shape(spec.hidden_size, spec.num_layers)
    ids = {t: tokenizer.convert_tokens_to_ids(t) for t in
           (PAD_TOKEN, IM_START, IM_END, VISION_START, VISION_END, IMAGE_PAD, VIDEO_PAD)}
    text_config = dict(
        vocab_size=len(tokenizer),
        hidden_size=spec.hidden_size,
        intermediate_size=shape["intermediate"],
        num_hidden_layers=spec.num_layers,
        num_attention_heads=shape["heads"],
        num_key_value_heads=shape["kv_heads"],
        max_position_embeddings=4096,
        rope_parameters={"rope_type": "default", "rope_theta": TINY_ROPE_THETA,
                         "mrope_section": mrope_section(shape["head_dim"])},
        bos_token_id=ids[PAD_TOKEN],
        eos_token_id=ids[IM_END],
        pad_token_id=ids[PAD_TOKEN],
    )
    vision_config = dict(
        depth=shape["vision_depth"],
        hidden_size=shape["vision_hidden"],
        intermediate_size=2 * shape["vision_hidden"],
        num_heads=shape["vision_heads"],
        fullatt_block_indexes=[shape["vision_depth"] - 1],
        out_hidden_size=spec.hidden_size,
        patch_size=PATCH_SIZE,
        spatial_merge_size=MERGE_SIZE,
        temporal_patch_size=2,
        window_size=112,
    )
    return Qwen2_5_VLConfig(
        text_config=text_config,
        vision_config=vision_config,
        image_token_id=ids[IMAGE_PAD],
        video_token_id=ids[VIDEO_PAD],
        vision_start_token_id=ids[VISION_START],
        vision_end_token_id=ids[VISION_END],
        tie_word_embeddings=False,
    )


def build_tiny_backbone(config: BackboneConfig, tokenizer: PreTrainedTokenizerBase) -> QwenVLBackbone:
    """Random-init tiny Qwen2.5-VL (seed it with torch.manual_seed beforehand)."""
    hf_config = tiny_hf_config(config, tokenizer)
    hf_config._attn_implementation = ATTN_IMPLEMENTATION
    hf = Qwen2_5_VLForConditionalGeneration(hf_config)
    return QwenVLBackbone(hf.to(TORCH_DTYPES[config.dtype]).eval())


def load_hf_backbone(path: str, dtype: str = "float32", device: str | torch.device = "cpu") -> QwenVLBackbone:
    """Load a local Hugging Face Qwen2.5-VL directory (safetensors only, never pickle)."""
    hf, info = Qwen2_5_VLForConditionalGeneration.from_pretrained(
        path,
        dtype=TORCH_DTYPES[dtype],
        attn_implementation=ATTN_IMPLEMENTATION,
        use_safetensors=True,
        local_files_only=True,
        device_map={"": str(device)},
        output_loading_info=True,
    )
    problems = {k: v for k, v in info.items() if k in ("missing_keys", "mismatched_keys") and v}
    if problems:
        raise ValueError(f"backbone weights in {path} do not match its config: {summarize_problems(problems)}")
    return QwenVLBackbone(hf.eval())


def summarize_problems(problems: dict) -> str:
    return "; ".join(f"{k}: {sorted(map(str, v))[:5]}{' ...' if len(v) > 5 else ''}" for k, v in problems.items())
