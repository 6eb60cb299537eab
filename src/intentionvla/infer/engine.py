"""The fast inference path: one KV cache from the image to the action queries.

    1. vision + prefill   [image; prompt]                  -> cache, logits of 1st token
    2. decode             greedy reasoning, one token per step, stops at <|im_end|>
                          (or the token budget); every kept token enters the cache
    3. query pass         only the N query embeddings, continuing the cache at the right
                          M-RoPE positions -> query states (1, N, D)
    4. denoise            K DDIM steps of the DiT -> normalized chunk -> unnormalized (H, 7)

Step 3 equals a full forward over [image; prompt; reasoning; queries] (tested), without
recomputing the image and prompt. `reasoning=` skips step 2 and reuses a given text.
"""
from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from transformers import DynamicCache

from ..model.checkpoint import load_policy
from ..model.inputs import encode_prompt, encode_text
from ..model.modeling_intentionvla import IntentionVLAPolicy
from ..model.normalization import Normalizer
from ..model.tokenizer import IM_END, PAD_TOKEN
from .constrained import PhraseConstraint

TIMING_KEYS = ("vision_prefill_s", "decode_s", "query_s", "denoise_s", "total_s")


@dataclass
class InferenceResult:
    actions: np.ndarray  # (H, 7) float32, unnormalized (dataset action convention)
    reasoning: str  # decoded (or given) reasoning text; "" for action-only
    timing: dict[str, float]  # TIMING_KEYS, seconds
    reasoning_ids: list[int] = field(default_factory=list)  # tokens fed before the queries
    stop_reason: str = "none"  # "end_token" | "max_tokens" | "given" | "none"


@dataclass
class _Context:
    """A KV cache positioned after [image; prompt; reasoning]."""

    cache: DynamicCache
    next_index: int  # sequence index of the next token to feed
    rope_delta: int  # M-RoPE position = sequence index + rope_delta (text after the image)


class InferenceEngine:
    """Stateless per request (thread-safe through a lock); holds the policy and stats.

    `infer(..., seed=n)` fixes the diffusion noise of one call; otherwise it comes from the
    engine's generator (`seed` at construction) or, with seed=None, torch's global RNG.
    `reasoning_choices` (default: the config's) constrains decoding to those phrases."""

    def __init__(self, policy: IntentionVLAPolicy, normalizer: Normalizer, seed: int | None = None,
                 max_reasoning_tokens: int | None = None, num_inference_steps: int | None = None,
                 reasoning_choices: list[str] | None = None):
        if "action" not in normalizer.stats:
            raise ValueError("the normalizer has no 'action' statistics")
        if policy.config.use_state and "state" not in normalizer.stats:
            raise ValueError("use_state=True but the normalizer has no 'state' statistics")
        self.policy = policy.eval()
        self.normalizer = normalizer
        self.config = policy.config
        self.max_reasoning_tokens = (policy.config.reasoning_budget if max_reasoning_tokens is None
                                     else max_reasoning_tokens)
        self.num_inference_steps = num_inference_steps or policy.config.num_inference_steps
        # seed=None: diffusion noise from torch's global RNG (torch.manual_seed replays it);
        # an int: a private generator, so other torch code cannot shift the samples.
        self._generator = None if seed is None else self._new_generator(seed)
        tok = policy.tokenizer
        end_id = tok.convert_tokens_to_ids(IM_END)
        self.stop_ids = {end_id, tok.convert_tokens_to_ids(PAD_TOKEN)}
        choices = reasoning_choices if reasoning_choices is not None else policy.config.reasoning_choices
        self.constraint = PhraseConstraint(choices, tok, end_id) if choices else None
        if self.constraint and self.max_reasoning_tokens < self.constraint.max_phrase_tokens:
            raise ValueError(f"max_reasoning_tokens ({self.max_reasoning_tokens}) is shorter than the longest "
                             f"reasoning choice ({self.constraint.max_phrase_tokens} tokens)")
        self._lock = threading.Lock()

    @classmethod
    def from_checkpoint(cls, path: str | Path, device: str | torch.device = "cpu",
                        dtype: str | torch.dtype | None = None, **kwargs: Any) -> InferenceEngine:
        """Load CKPT (see model.checkpoint) and wrap it; kwargs go to __init__."""
        loaded = load_policy(path, device=device, dtype=dtype)
        return cls(loaded.policy, loaded.normalizer, **kwargs)

    @property
    def observation_schema(self) -> dict[str, Any]:
        """What `infer` accepts and returns (JSON-able; the server publishes it)."""
        cfg = self.config
        return {
            "policy_type": cfg.policy_type,
            "image": {"shape": list(cfg.image_shape), "dtype": "uint8", "layout": "HWC RGB",
                      "note": "any H, W is accepted and resized by the processor"},
            "state": {"shape": [cfg.state_dim], "dtype": "float32", "required": cfg.use_state},
            "instruction": {"type": "str"},
            "reasoning": {"type": "str", "required": False,
                          "note": "reuse a previous reasoning (skips decoding)"},
            "prompt_template": cfg.prompt_template,
            "actions": {"shape": [cfg.chunk_size, cfg.action_dim], "dtype": "float32"},
            "max_reasoning_tokens": self.max_reasoning_tokens,
            "num_inference_steps": self.num_inference_steps,
        }

    # ------------------------------------------------------------------ public
    @torch.inference_mode()
    def infer(self, image: np.ndarray, instruction: str, state: np.ndarray | None = None,
              reasoning: str | None = None, *, seed: int | None = None) -> InferenceResult:
        """Image (H, W, 3) uint8 + instruction [+ state (7,)] -> action chunk, reasoning, timing."""
        if not isinstance(instruction, str) or not instruction.strip():
            raise ValueError("instruction must be a non-empty string")
        state_t = self._prepare_state(state)
        with self._lock:
            generator = self._generator if seed is None else self._new_generator(seed)
            timing = dict.fromkeys(TIMING_KEYS, 0.0)
            start = time.perf_counter()
            feats, text, ids, stop = self._query_states(image, instruction, reasoning, timing)
            t0 = time.perf_counter()
            normalized = self.policy.sample_actions(feats, self.num_inference_steps, state_t, generator)
            actions = self.normalizer.unnormalize("action", normalized[0].float().cpu().numpy())
            timing["denoise_s"] = self._elapsed(t0)
            timing["total_s"] = self._elapsed(start)
        return InferenceResult(actions.astype(np.float32), text, timing, ids, stop)

    def warmup(self, runs: int = 1) -> None:
        """Run `runs` throw-away inferences on a blank image (first calls are slow)."""
        h, w, _ = self.config.image_shape
        state = np.zeros(self.config.state_dim, np.float32)
        for _ in range(runs):
            self.infer(np.zeros((h, w, 3), np.uint8), "warm up", state, seed=0)

    def query_states(self, image: np.ndarray, instruction: str,
                     reasoning: str | None = None) -> tuple[torch.Tensor, str, list[int]]:
        """Steps 1-3 only: (query states (1, N, D) fp32, reasoning text, reasoning ids)."""
        with torch.inference_mode(), self._lock:
            feats, text, ids, _ = self._query_states(image, instruction, reasoning, dict.fromkeys(TIMING_KEYS, 0.0))
        return feats, text, ids

    # ---------------------------------------------------------------- pipeline
    def _query_states(self, image, instruction, reasoning, timing):
        """Steps 1-3 -> (query states (1, N, D) fp32, reasoning text, its ids, stop reason)."""
        policy = self.policy
        t0 = time.perf_counter()
        prompt = encode_prompt(policy.processor, image, policy.user_text(instruction))
        if not self.config.uses_reasoning:
            known, text, stop = [], "", "none"
        elif reasoning is not None:
            known, text, stop = encode_text(policy.processor, reasoning), reasoning, "given"
        else:
            known, text, stop = None, "", ""  # decoded below
        ctx, logits = self._prefill(prompt, known or [])
        timing["vision_prefill_s"] = self._elapsed(t0)

        t0 = time.perf_counter()
        ids = known
        if known is None:
            ids, stop = self._decode(ctx, logits)
            text = policy.tokenizer.decode(ids, skip_special_tokens=True)
        timing["decode_s"] = self._elapsed(t0)

        t0 = time.perf_counter()
        queries = policy.queries[None].to(policy.backbone.dtype)  # (1, N, D)
        feats = self._extend(ctx, queries).float()  # (1, N, D): the query pass
        timing["query_s"] = self._elapsed(t0)
        return feats, text, ids, stop

    def _prefill(self, prompt, tail_ids: list[int]) -> tuple[_Context, torch.Tensor]:
        """Vision encoder + [prompt; tail] into a fresh cache -> (context, last logits (V,))."""
        backbone, device = self.policy.backbone, self.policy.device
        ids = torch.cat([prompt.input_ids, torch.tensor(tail_ids, dtype=torch.long)])[None].to(device)  # (1, L)
        grid = prompt.image_grid_thw.to(device)
        positions, delta = backbone.rope_positions(ids, grid)  # (3, 1, L), (1, 1)
        cache = backbone.new_cache()
        hidden = backbone(backbone.embed(ids), positions, input_ids=ids,
                          pixel_values=prompt.pixel_values.to(device, backbone.dtype),
                          image_grid_thw=grid, cache=cache)  # (1, L, D)
        ctx = _Context(cache, ids.shape[1], int(delta[0, 0]))
        return ctx, backbone.logits(hidden[0, -1])

    def _extend(self, ctx: _Context, embeds: torch.Tensor) -> torch.Tensor:
        """Feed embeds (1, T, D) after the cached tokens -> hidden (1, T, D); cache grows."""
        t = embeds.shape[1]
        pos = torch.arange(ctx.next_index, ctx.next_index + t, device=embeds.device) + ctx.rope_delta
        hidden = self.policy.backbone(embeds, pos.view(1, 1, t).expand(3, 1, t), cache=ctx.cache)
        ctx.next_index += t
        return hidden

    def _decode(self, ctx: _Context, logits: torch.Tensor) -> tuple[list[int], str]:
        """Greedy reasoning; kept tokens enter the cache (the end token does not)."""
        backbone, ids = self.policy.backbone, []
        for _ in range(self.max_reasoning_tokens):
            if self.constraint is None:
                token = int(logits.argmax())
            else:  # best token among those that keep the text inside the phrase set
                allowed = self.constraint.allowed(ids)
                token = allowed[int(logits[allowed].argmax())]
            if token in self.stop_ids:
                return ids, "end_token"
            ids.append(token)
            embed = backbone.embed(torch.tensor([[token]], device=self.policy.device))  # (1, 1, D)
            logits = backbone.logits(self._extend(ctx, embed)[0, -1])
        return ids, "max_tokens"

    # ----------------------------------------------------------------- helpers
    def _prepare_state(self, state: np.ndarray | None) -> torch.Tensor | None:
        if not self.config.use_state:
            return None
        if state is None:
            raise ValueError("this policy uses the robot state: pass state (7,) float32")
        state = np.asarray(state, dtype=np.float32)
        if state.shape != (self.config.state_dim,):
            raise ValueError(f"state must have shape ({self.config.state_dim},), got {state.shape}")
        if not np.isfinite(state).all():
            raise ValueError("state contains NaN or inf")
        normalized = self.normalizer.normalize("state", state)
        return torch.from_numpy(normalized)[None].to(self.policy.device)

    def _new_generator(self, seed: int) -> torch.Generator:
        return torch.Generator(device=self.policy.device).manual_seed(int(seed))

    def _elapsed(self, t0: float) -> float:
        if self.policy.device.type == "cuda":
            torch.cuda.synchronize(self.policy.device)
        return time.perf_counter() - t0
