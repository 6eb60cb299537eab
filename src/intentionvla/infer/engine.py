"""The fast inference path: one KV cache from the image to the action queries.

    1. vision + prefill   [image; prompt]                  -> cache, logits of 1st token
    2. decode             intentionvla with a grammar (default): constrained greedy over
                          the compact phrases, forced tokens appended without a model
                          step (see `constrained`): a few steps, whatever the length.
                          Otherwise (ecot, `constrained=False`): free greedy (`greedy`),
                          stops at <|im_end|> or the token budget; one step a token, or
                          fewer with a `draft` (the episode's previous chain: the guessed
                          tokens the model agrees with are kept from one pass); with a
                          reasoning vocabulary (ecot's checkpoints record their chains'
                          tokens) the argmax is over those tokens' rows of the LM head only
    3. query pass         the reasoning tokens not yet in the cache + the N query
                          embeddings in one pass, continuing the cache at the right M-RoPE
                          positions -> query states (1, N, D)
    4. denoise            K DDIM steps of the DiT -> normalized chunk -> unnormalized (H, 7)
                          -> the one core.action_chunk.ActionChunk (model.action_space.policy_chunk)

pi0 (core.policy_types' action_expert "pi0") has no step 2 and no query pass: step 3 hands
the prefilled cache to its expert as the prefix, and step 4 is its Euler steps.
Step 3 equals a full forward over [image; prompt; reasoning; queries] (tested), without
recomputing the image and prompt. `reasoning=` skips step 2 and reuses a given text.
The passes themselves are the policy's (prefill, feed, action_condition): the engine works
with every backbone family.
"""
from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from ..core.action_chunk import ActionChunk
from ..core.grammar import compact_phrases, paired_phrases
from ..model.action_head import snap_gripper
from ..model.action_space import policy_chunk
from ..model.backbone import ExpertPrefix, KVContext
from ..model.checkpoint import load_policy
from ..model.inputs import encode_prompt, encode_text
from ..model.modeling_intentionvla import IntentionVLAPolicy
from ..model.normalization import Normalizer
from ..model.processor import PATCH_SIZE
from ..model.tokenizer import IM_END, PAD_TOKEN
from .constrained import Decoded, PhraseConstraint
from .greedy import greedy_decode

MIN_IMAGE_SIDE = PATCH_SIZE  # pixels: at least one vision patch (smaller sides are ambiguous)
MAX_ASPECT_RATIO = 200  # the Qwen2-VL image processor's limit

TIMING_KEYS = ("vision_prefill_s", "decode_s", "query_s", "denoise_s", "total_s")


@dataclass
class QueryStates:
    """Steps 1-3 of one inference: what the action expert and the object_poses head read."""

    features: torch.Tensor | ExpertPrefix  # what the action expert reads: (1, N, D) fp32 query states, or pi0's prefix
    prompt_state: torch.Tensor  # (1, D) fp32: the prompt's state (before the reasoning; the mean of its text tokens')
    reasoning: str  # decoded (or given) text; "" for action-only
    reasoning_ids: list[int]  # tokens fed before the queries
    stop_reason: str
    decode_steps: int


@dataclass
class InferenceResult:
    chunk: ActionChunk  # actions (H, 7), a relative policy's world-frame targets (H, 3), normalized (H, 7)
    reasoning: str  # decoded (or given) reasoning text; "" for action-only
    timing: dict[str, float]  # TIMING_KEYS, seconds
    reasoning_ids: list[int] = field(default_factory=list)  # tokens fed before the queries
    stop_reason: str = "none"  # "end_token" | "max_tokens" | "given" | "none"
    decode_steps: int = 0  # model forward passes while decoding (prefill and query pass excluded)

    @property
    def actions(self) -> np.ndarray:
        """(H, 7) float32: the chunk's per-step actions (`chunk.actions`; a relative policy's
        open-loop deltas to its targets)."""
        return self.chunk.actions


class InferenceEngine:
    """Stateless per request (thread-safe through a lock); holds the policy and stats.

    `infer(..., seed=n)` fixes the diffusion noise of one call; otherwise it comes from the
    engine's generator (`seed` at construction) or, with seed=None, torch's global RNG.

    Reasoning grammar, first found: `reasoning_choices` (phrases), `reasoning_objects`
    (object names -> `paired_phrases`), the config's `reasoning_choices`, and (from_checkpoint)
    the checkpoint's `extra["reasoning_objects"]`.
    `constrained`: None (default) decodes under the grammar for intentionvla policies when
    there is one; False: free greedy decoding (`stop_ids` end it); True: under the grammar
    for any reasoning policy. Under the grammar the phrase's end stops decoding, and
    `max_reasoning_tokens` (or the config's) only bounds free decoding; passing one shorter
    than the longest phrase together with the grammar is an error.
    `reasoning_vocabulary` (token ids; from_checkpoint: `extra["reasoning_vocabulary"]`, which
    stage 1 records for a policy that reasons without a grammar, ECoT) limits free decoding to
    those tokens and the end: the argmax reads their rows of the LM head only (on the small
    preset the 49k-row head is a third of a decode step; docs/serving.md). It changes a
    decode only where the full argmax is a token no training reasoning contains."""

    def __init__(self, policy: IntentionVLAPolicy, normalizer: Normalizer, seed: int | None = None,
                 max_reasoning_tokens: int | None = None, num_inference_steps: int | None = None,
                 reasoning_choices: list[str] | None = None, reasoning_objects: list[str] | None = None,
                 constrained: bool | None = None, reasoning_vocabulary: list[int] | None = None):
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
        self.stop_ids = {end_id, tok.convert_tokens_to_ids(PAD_TOKEN)}  # free decoding only
        self.vocabulary = None if reasoning_vocabulary is None else _vocabulary(
            reasoning_vocabulary, self.stop_ids, len(tok), policy.device)  # (K,) sorted token ids, or None
        if reasoning_choices is not None and reasoning_objects is not None:
            raise ValueError("pass reasoning_choices or reasoning_objects, not both")
        # the objects a paired reasoning may name ([]: none, or a grammar of plain phrases)
        self.reasoning_objects = sorted(reasoning_objects or [])
        if reasoning_objects is not None:  # the pair, then the phrase (annotate.formats: the compact format)
            reasoning_choices = paired_phrases(reasoning_objects)
        choices = reasoning_choices if reasoning_choices is not None else policy.config.reasoning_choices
        self.constraint = PhraseConstraint(choices, tok, end_id) if choices is not None else None
        self._explicit_budget = max_reasoning_tokens is not None  # the config's is a free-decoding budget
        self.constrained = constrained
        self._lock = threading.Lock()

    @classmethod
    def from_checkpoint(cls, path: str | Path, device: str | torch.device = "cpu",
                        dtype: str | torch.dtype | None = None, **kwargs: Any) -> InferenceEngine:
        """Load CKPT (see model.checkpoint) and wrap it; kwargs go to __init__."""
        loaded = load_policy(path, device=device, dtype=dtype)
        objects = loaded.extra.get("reasoning_objects")  # the trainer's object vocabulary, if saved
        if loaded.extra.get("reasoning_vocabulary") and "reasoning_vocabulary" not in kwargs:
            kwargs["reasoning_vocabulary"] = loaded.extra["reasoning_vocabulary"]
        if (objects and loaded.policy.config.reasoning_choices is None
                and not {"reasoning_choices", "reasoning_objects"} & set(kwargs)):
            if loaded.extra.get("reasoning_grammar") == "paired":
                kwargs["reasoning_objects"] = objects
            else:  # trained before the pair led the phrase: its own grammar
                kwargs["reasoning_choices"] = compact_phrases(objects)
        return cls(loaded.policy, loaded.normalizer, **kwargs)

    @property
    def constrained(self) -> bool:
        """Whether reasoning is decoded under the phrase grammar (settable; None = default)."""
        return self._constrained

    @constrained.setter
    def constrained(self, value: bool | None) -> None:
        if value is None:
            value = self.config.kind.grammar and self.constraint is not None
        if value and self.constraint is None:
            raise ValueError("constrained decoding needs a reasoning grammar: pass reasoning_choices= or "
                             "reasoning_objects= (or save PolicyConfig.reasoning_choices in the checkpoint)")
        if value and self._explicit_budget and self.max_reasoning_tokens < self.constraint.max_phrase_tokens:
            raise ValueError(f"max_reasoning_tokens ({self.max_reasoning_tokens}) is shorter than the longest "
                             f"reasoning choice ({self.constraint.max_phrase_tokens} tokens)")
        self._constrained = bool(value)

    @property
    def reasoning_token_bound(self) -> int:
        """Most reasoning tokens one inference can decode."""
        if not self.config.uses_reasoning:
            return 0
        return self.constraint.max_phrase_tokens if self.constrained else self.max_reasoning_tokens

    @property
    def observation_schema(self) -> dict[str, Any]:
        """What `infer` accepts and returns (JSON-able; the server publishes it)."""
        cfg = self.config
        return {
            "policy_type": cfg.policy_type,
            "image": {"shape": [None, None, 3], "dtype": "uint8", "layout": "HWC RGB",
                      "min_side": MIN_IMAGE_SIDE, "max_aspect_ratio": MAX_ASPECT_RATIO,
                      "nominal_shape": list(cfg.image_shape),
                      "note": f"any H, W >= {MIN_IMAGE_SIDE} px with aspect ratio <= {MAX_ASPECT_RATIO}; "
                              f"resized by the processor to at most {cfg.backbone.image_max_pixels} pixels"},
            "state": {"shape": [cfg.state_dim], "dtype": ["float32", "float64"], "cast": "float32",
                      "required": self.needs_state},
            "instruction": {"type": "str"},
            "reasoning": {"type": "str", "required": False,
                          "note": "reuse a previous reasoning (skips decoding)"},
            "prompt_template": cfg.prompt_template,
            "actions": {"shape": [cfg.chunk_size, cfg.action_dim], "dtype": "float32",
                        "action_space": cfg.action_space},
            "max_reasoning_tokens": self.reasoning_token_bound,
            "constrained_reasoning": self.constrained,
            "num_inference_steps": self.num_inference_steps,
        }

    # ------------------------------------------------------------------ public
    @torch.inference_mode()
    def infer(self, image: np.ndarray, instruction: str, state: np.ndarray | None = None,
              reasoning: str | None = None, *, seed: int | None = None,
              draft: list[int] | None = None) -> InferenceResult:
        """Image (H, W, 3) uint8 + instruction [+ state (7,)] -> action chunk, reasoning, timing.
        `draft`: token ids free decoding looks its guesses up in (e.g. the previous call's
        `reasoning_ids`; module `greedy`); it changes the passes, not the greedy chain."""
        if not isinstance(instruction, str) or not instruction.strip():
            raise ValueError("instruction must be a non-empty string")
        _check_image_size(image)
        state = self._check_state(state)
        state_t = self._state_token(state)
        with self._lock:
            generator = self._generator if seed is None else self._new_generator(seed)
            timing = dict.fromkeys(TIMING_KEYS, 0.0)
            start = time.perf_counter()
            vlm = self._query_states(image, instruction, reasoning, timing, draft or [])
            t0 = time.perf_counter()
            poses = None
            if self.config.pose is not None:  # the objects the policy names, located in the image
                pixels = np.asarray(image.convert("RGB") if hasattr(image, "convert") else image, dtype=np.uint8)
                poses = self.policy.pose_tokens(pixels[None], state[None], vlm.prompt_state,
                                                [instruction], [vlm.reasoning])
            normalized = self.policy.sample_actions(vlm.features, self.num_inference_steps, state_t, generator, poses)
            normalized = normalized[0].float().cpu().numpy()  # (H, 7)
            actions = self.normalizer.unnormalize("action", normalized)
            if self.config.binary_gripper:
                actions = snap_gripper(actions)
            chunk = policy_chunk(actions, self.config.action_space, None if state is None else state[:3], normalized)
            timing["denoise_s"] = self._elapsed(t0)
            timing["total_s"] = self._elapsed(start)
        return InferenceResult(chunk, vlm.reasoning, timing, vlm.reasoning_ids, vlm.stop_reason, vlm.decode_steps)

    def warmup(self, runs: int = 1) -> None:
        """Run `runs` throw-away inferences on a blank image (first calls are slow)."""
        h, w, _ = self.config.image_shape
        state = np.zeros(self.config.state_dim, np.float32)
        for _ in range(runs):
            self.infer(np.zeros((h, w, 3), np.uint8), "warm up", state, seed=0)

    def query_states(self, image: np.ndarray, instruction: str, reasoning: str | None = None) -> QueryStates:
        """Steps 1-3 only."""
        _check_image_size(image)
        with torch.inference_mode(), self._lock:
            return self._query_states(image, instruction, reasoning, dict.fromkeys(TIMING_KEYS, 0.0), [])

    # ---------------------------------------------------------------- pipeline
    def _query_states(self, image, instruction, reasoning, timing, draft: list[int]) -> QueryStates:
        """Steps 1-3, timed into `timing`."""
        policy = self.policy
        t0 = time.perf_counter()
        prompt = encode_prompt(policy.processor, image, policy.user_text(instruction))
        if not self.config.uses_reasoning:
            known, text, stop = [], "", "none"
        elif reasoning is not None:
            known, text, stop = encode_text(policy.processor, reasoning), reasoning, "given"
        else:
            known, text, stop = None, "", ""  # decoded below
        ctx, logits = policy.prefill(prompt, known or [])
        timing["vision_prefill_s"] = self._elapsed(t0)

        t0 = time.perf_counter()
        decoded = Decoded(known, [], stop, 0) if known is not None else self._decode(ctx, logits, draft)
        if known is None:
            text = policy.tokenizer.decode(decoded.ids, skip_special_tokens=True)
        timing["decode_s"] = self._elapsed(t0)

        t0 = time.perf_counter()
        feats = policy.action_condition(ctx, decoded.pending)  # query states (1, N, D), or pi0's prefix
        timing["query_s"] = self._elapsed(t0)
        return QueryStates(feats, ctx.prompt_state, text, decoded.ids, decoded.stop_reason, decoded.steps)

    def _decode(self, ctx: KVContext, logits: torch.Tensor, draft: list[int]) -> Decoded:
        """The reasoning after the prefill; `logits` (V,) predict its first token. Kept
        tokens enter the cache (now, or as `pending` in the query pass); the end does not."""
        if self.constrained:
            return self.constraint.decode(logits, lambda ids: self.policy.feed(ctx, ids))
        vocab = self.vocabulary
        return greedy_decode(logits if vocab is None else logits[vocab],  # (K,): the vocabulary's tokens
                             lambda ids: self.policy.score(ctx, ids, vocab), ctx.rewind, self.stop_ids,
                             self.max_reasoning_tokens, vocab, draft)

    # ----------------------------------------------------------------- helpers
    @property
    def needs_state(self) -> bool:
        """The robot state is required: as a DiT token (use_state), to place a relative
        chunk's targets in the world, or for the object poses relative to the gripper."""
        return self.config.use_state or self.config.action_space == "relative" or self.config.pose is not None

    def _check_state(self, state: np.ndarray | None) -> np.ndarray | None:
        """The state (7,) float32, validated (None where the policy needs none)."""
        if not self.needs_state:
            return None
        if state is None:
            why = ("uses the robot state" if self.config.use_state or self.config.pose is not None
                   else "predicts targets relative to the gripper")
            raise ValueError(f"this policy {why}: pass state (7,) float32")
        state = np.asarray(state, dtype=np.float32)
        if state.shape != (self.config.state_dim,):
            raise ValueError(f"state must have shape ({self.config.state_dim},), got {state.shape}")
        if not np.isfinite(state).all():
            raise ValueError("state contains NaN or inf")
        return state

    def _state_token(self, state: np.ndarray | None) -> torch.Tensor | None:
        """(1, 7) normalized state for the DiT's state token, None unless use_state."""
        if not self.config.use_state:
            return None
        normalized = self.normalizer.normalize("state", state)
        return torch.from_numpy(normalized)[None].to(self.policy.device)

    def _new_generator(self, seed: int) -> torch.Generator:
        return torch.Generator(device=self.policy.device).manual_seed(int(seed))

    def _elapsed(self, t0: float) -> float:
        if self.policy.device.type == "cuda":
            torch.cuda.synchronize(self.policy.device)
        return time.perf_counter() - t0


def _vocabulary(ids: list[int], stop_ids: set[int], vocab_size: int, device) -> torch.Tensor:
    """Free decoding's token ids + the stop tokens -> (K,) sorted long tensor; an id outside
    the tokenizer is an error (a vocabulary saved with another tokenizer)."""
    bad = sorted(i for i in ids if not 0 <= int(i) < vocab_size)
    if bad:
        raise ValueError(f"reasoning_vocabulary holds token ids outside this tokenizer's {vocab_size}: "
                         f"{bad[:5]}")
    return torch.tensor(sorted({int(i) for i in ids} | stop_ids), dtype=torch.long, device=device)


def _check_image_size(image: Any) -> None:
    """Reject images the processor would misread (sides of 1 or 3 px look like channels)
    or refuse (aspect ratio); dtype and layout are checked by `encode_prompt`."""
    if isinstance(image, np.ndarray) and image.ndim == 3:
        h, w = image.shape[:2]
    elif hasattr(image, "size") and isinstance(image.size, tuple):  # PIL: (W, H)
        w, h = image.size
    else:
        return
    if min(h, w) < MIN_IMAGE_SIDE:
        raise ValueError(f"image is {h}x{w} px; both sides must be >= {MIN_IMAGE_SIDE} px")
    if max(h, w) / min(h, w) > MAX_ASPECT_RATIO:
        raise ValueError(f"image is {h}x{w} px; the aspect ratio must be <= {MAX_ASPECT_RATIO}")
