"""IntentionVLA policy: a VLM backbone (model.backbone's interface: Qwen2.5-VL or the
composite CNN + Llama) + an action expert, the policy type's (core.policy_types):

    "dit"  [image; user text; reasoning; Q_1..Q_N] --VLM--> query states z (B, N, D)
           z --connector--> c (B, N, D_diff) --DiT (DDIM, K steps)--> action chunk (B, H, 7)
    "pi0"  [image; user text] --VLM--> per-layer keys and values (model.backbone.ExpertPrefix)
           --pi0 expert (flow matching, Euler steps)--> action chunk (B, H, 7); no queries

policy_type "intentionvla" uses compact reasoning, "ecot" the long chain of thought,
"action-only" no reasoning (queries follow the instruction), "pi0" no reasoning and the
pi0 expert. Actions are normalized outside the policy (see `normalization.Normalizer`);
the action expert runs in fp32. The trainer and the engine see one "condition" of the
expert: the query states (dit) or the prefix (pi0); both index like a tensor.

Trainer-facing API:
    build_lm_batch(images, prompts, targets) -> batch;   lm_loss(batch) -> scalar
    build_action_batch(images, instructions, reasonings) -> batch
    query_features(batch, grad=False) -> (B, N, D) fp32
    action_states(batch, grad=False) -> (condition, prompt states (B, D) fp32), one forward
        (the prompt state: the mean of its text tokens' final states)
    action_loss(condition, actions (B, H, A), n_noise_samples, state, pose_tokens) -> scalar
    sample_actions(condition, steps, state, generator, pose_tokens) -> (B, H, A) normalized
    object_poses (config.pose): the GroundedPoses head, None otherwise;
    selector_states(prompt_states) -> (B, 1, D) what its classifier reads
    pose_tokens(images, raw_state, prompt_states, instructions, reasonings) -> (B, N, D_diff) from the estimated poses

Inference-facing API (one KV cache from the image to the queries; infer.engine drives it):
    prefill(prompt, tail_ids) -> (ctx, next-token logits (V,)); ctx.prompt_state (1, D)
    feed(ctx, ids, vocab=None) -> next-token logits (V,) (or (K,) of vocab's ids)
    score(ctx, ids, vocab=None) -> the logits after each of the ids (T, V) (or (T, K))
    query_pass(ctx, pending_ids) -> (1, N, D) fp32
    action_condition(ctx, pending_ids) -> the expert's condition: query_pass's, or the cache as a prefix
"""
from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from intentionvla.core.prompts import fill_prompt

from . import inputs
from .action_head import ActionExpert
from .backbone import ExpertPrefix, KVContext, QwenVLBackbone, context_prefix
from .configuration_intentionvla import PolicyConfig
from .object_poses.localizer import GroundedPoses
from .pi0_expert import Pi0ActionExpert
from .processor import ImageOnlyQwenProcessor
from .object_poses.text_encoder import embedding_dim

Condition = torch.Tensor | ExpertPrefix  # what the action expert reads: query states (B, N, D) or pi0's prefix


class IntentionVLAPolicy(nn.Module):
    def __init__(self, config: PolicyConfig, backbone: QwenVLBackbone | nn.Module,
                 processor: ImageOnlyQwenProcessor):
        super().__init__()
        config.validate()
        self.config = config
        self.backbone = backbone
        self.processor = processor  # not a module: tokenizer + image processor
        d = backbone.hidden_size
        if self.uses_prefix:  # pi0: no queries, the expert reads the VLM's keys and values
            self.register_parameter("queries", None)
            self.action_expert = Pi0ActionExpert.from_config(config, backbone.language_model)
        else:
            self.queries = nn.Parameter(torch.randn(config.num_queries, d) * 0.02)  # (N, D)
            self.action_expert = ActionExpert.from_config(config, vlm_dim=d)
        pose = config.pose
        self.object_poses = (GroundedPoses(d, config.num_queries, config.diffusion_hidden, pose.objects,
                                           config.image_shape[0], readout=pose.readout,
                                           namer_dim=embedding_dim(pose.text_encoder) if pose.namer == "text" else 0)
                             if pose is not None else None)

    @property
    def tokenizer(self):
        return self.processor.tokenizer

    @property
    def uses_prefix(self) -> bool:
        """The action expert is pi0's: it reads the [image; instruction] prefix, not queries."""
        return self.config.kind.action_expert == "pi0"

    @property
    def device(self) -> torch.device:
        return next(self.action_expert.parameters()).device

    def user_text(self, instruction: str) -> str:
        """The user turn of the action path: `config.prompt_template` filled in (core.prompts)."""
        return fill_prompt(self.config.prompt_template, instruction)

    # ------------------------------------------------------------------ inputs
    def build_lm_batch(self, images: list, prompts: list[str], targets: list[str],
                       open_ended: list[bool] | None = None) -> dict[str, torch.Tensor]:
        """Stage-1 chat inputs (labels masked on the prompt; an `open_ended` target's end is
        not trained), on the policy's device."""
        return self.to_device(inputs.build_lm_batch(self.processor, images, prompts, targets, open_ended))

    def build_action_batch(self, images: list, instructions: list[str],
                           reasonings: list[str] | None = None) -> dict[str, torch.Tensor]:
        """Stage-2 inputs: [image; prompt_template(instruction); reasoning; N query slots]
        (pi0: [image; prompt_template(instruction)]).

        `reasonings` is ignored for policies without reasoning."""
        if not self.config.uses_reasoning:
            reasonings = None
        user = [self.user_text(i) for i in instructions]
        slots = 0 if self.uses_prefix else self.config.num_queries
        batch = inputs.build_action_batch(self.processor, images, user, reasonings, slots)
        return self.to_device(batch)

    def to_device(self, batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        """Move a batch to the policy device (pixel values in the backbone dtype)."""
        out = {k: v.to(self.device) for k, v in batch.items()}
        out["pixel_values"] = out["pixel_values"].to(self.backbone.dtype)
        return out

    # --------------------------------------------------------------- backbone
    def _backbone_hidden(self, batch: dict[str, torch.Tensor], with_queries: bool) -> torch.Tensor:
        """Full forward over a padded batch -> final hidden states (B, L, D)."""
        ids = batch["input_ids"]
        embeds = self.backbone.embed(ids)  # (B, L, D)
        if with_queries:
            qmask = batch["query_mask"]  # (B, L)
            queries = self.queries.to(embeds.dtype).expand(ids.shape[0], -1, -1)  # (B, N, D)
            embeds = embeds.masked_scatter(qmask[..., None], queries)
        return self.backbone.batch_hidden(embeds, batch)

    # ------------------------------------------------ KV-cached inference passes
    def prefill(self, prompt: inputs.PromptInputs, tail_ids: list[int]) -> tuple[KVContext, torch.Tensor]:
        """Vision + [prompt; tail] into a fresh cache -> (context, logits (V,) of the next token)."""
        ids = torch.cat([prompt.input_ids, torch.tensor(tail_ids, dtype=torch.long)])[None].to(self.device)
        ctx, hidden = self.backbone.prefill(ids, prompt.pixel_values.to(self.device, self.backbone.dtype),
                                            prompt.image_grid_thw.to(self.device))  # hidden (1, L, D)
        end = torch.tensor([len(prompt.input_ids) - 1], device=self.device)
        ctx.prompt_state = self._prompt_states(hidden, ids, end)  # (1, D), as action_states gives it
        return ctx, self.backbone.logits(hidden[0, -1])

    def embed_ids(self, ids: list[int]) -> torch.Tensor:
        """Token ids -> input embeddings (1, T, D) (T may be 0)."""
        return self.backbone.embed(torch.tensor([ids], dtype=torch.long, device=self.device))

    def score(self, ctx: KVContext, ids: list[int], vocab: torch.Tensor | None = None) -> torch.Tensor:
        """Extend the cache by `ids` (T tokens) in one pass -> next-token logits (T, V) after
        each (or (T, K) of the token ids `vocab` (K,) only)."""
        return self.backbone.logits(self.backbone.extend(ctx, self.embed_ids(ids))[0], vocab)

    def feed(self, ctx: KVContext, ids: list[int], vocab: torch.Tensor | None = None) -> torch.Tensor:
        """Extend the cache by `ids` in one pass -> next-token logits (V,) after the last
        (or (K,) of the token ids `vocab` (K,) only)."""
        return self.backbone.logits(self.backbone.extend(ctx, self.embed_ids(ids))[0, -1], vocab)

    def query_pass(self, ctx: KVContext, pending_ids: list[int]) -> torch.Tensor:
        """The reasoning tokens not yet in the cache + the N queries in one pass -> query
        states (1, N, D) fp32 (equal to a full forward over the whole sequence)."""
        queries = self.queries[None].to(self.backbone.dtype)  # (1, N, D)
        tail = torch.cat([self.embed_ids(pending_ids), queries], dim=1)  # (1, P + N, D)
        return self.backbone.extend(ctx, tail)[:, -queries.shape[1]:].float()

    def action_condition(self, ctx: KVContext, pending_ids: list[int]) -> Condition:
        """What the action expert reads after the prefill (and any reasoning): the query
        states (1, N, D) of query_pass, or (pi0) the cache itself as the expert's prefix."""
        if not self.uses_prefix:
            return self.query_pass(ctx, pending_ids)
        if pending_ids:
            raise ValueError("the pi0 expert reads the [image; instruction] prefix: no reasoning tokens")
        return context_prefix(ctx).to(dtype=torch.float32)

    def lm_loss(self, batch: dict[str, torch.Tensor]) -> torch.Tensor:
        """Next-token cross-entropy on the labelled (target) tokens of a stage-1 batch."""
        hidden = self._backbone_hidden(batch, with_queries=False)  # (B, L, D)
        labels = batch["labels"][:, 1:]  # token t+1 is predicted at t
        keep = labels != inputs.IGNORE_INDEX
        logits = self.backbone.logits(hidden[:, :-1][keep])  # (T, V), labelled positions only
        return F.cross_entropy(logits.float(), labels[keep])

    def query_features(self, batch: dict[str, torch.Tensor], grad: bool = False) -> torch.Tensor:
        """Final hidden states at the N query slots: (B, N, D) fp32.

        grad=False: no graph at all (frozen VLM, detached queries: features can be cached).
        grad=True: gradients reach the queries (and any backbone weights that require grad).
        """
        return self.action_states(batch, grad)[0]

    def action_states(self, batch: dict[str, torch.Tensor], grad: bool = False) -> tuple[Condition, torch.Tensor]:
        """One forward -> (condition, prompt states (B, D) fp32): the final hidden states at
        the N query slots (B, N, D) fp32, or (pi0) the prefix's per-layer keys and values; and
        the prompt's state (the mean of its text tokens'; before any reasoning, so it does not
        depend on it; `grad` as in query_features)."""
        with torch.set_grad_enabled(grad and torch.is_grad_enabled()):
            if self.uses_prefix:
                prefix, hidden = self.backbone.expert_prefix(batch)  # hidden (B, L, D)
                prompt = self._prompt_states(hidden, batch["input_ids"], batch["prompt_end"])
                return prefix.to(dtype=torch.float32), prompt
            hidden = self._backbone_hidden(batch, with_queries=True)  # (B, L, D)
            b = hidden.shape[0]
            queries = hidden[batch["query_mask"]].view(b, self.config.num_queries, -1).float()
            return queries, self._prompt_states(hidden, batch["input_ids"], batch["prompt_end"])

    def _prompt_states(self, hidden: torch.Tensor, input_ids: torch.Tensor, prompt_end: torch.Tensor) -> torch.Tensor:
        """Final hidden states (B, L, D), ids (B, L), index of each row's last prompt token
        (B,) -> the prompt's state (B, D) fp32: the mean over its text tokens (image
        placeholders left out). It depends on the image and the instruction only, never on
        the reasoning after them."""
        positions = torch.arange(input_ids.shape[1], device=input_ids.device)  # (L,)
        text = (positions[None] <= prompt_end[:, None]) & (input_ids != self.backbone.image_token_id)  # (B, L)
        weights = text.float() / text.sum(1, keepdim=True)  # (B, L)
        return torch.einsum("bl,bld->bd", weights, hidden.float())

    # ---------------------------------------------------------- action expert
    def action_loss(
        self,
        condition: Condition,  # query states (B, N, D) or pi0's prefix
        actions: torch.Tensor,  # (B, H, A), normalized
        n_noise_samples: int = 1,
        state: torch.Tensor | None = None,  # (B, S), normalized; only with use_state
        generator: torch.Generator | None = None,
        pose_tokens: torch.Tensor | None = None,  # (B, N, D_diff); only with the pose head
    ) -> torch.Tensor:
        """The expert's loss (the DiT's diffusion MSE, pi0's flow matching); `n_noise_samples`
        noise draws per condition (CogACT style)."""
        return self.action_expert.loss(condition, actions, n_noise_samples, state, generator,
                                       self._checked_pose_tokens(pose_tokens), **self._expert_kwargs())

    def sample_actions(
        self,
        condition: Condition,  # query states (B, N, D) or pi0's prefix
        steps: int | None = None,
        state: torch.Tensor | None = None,
        generator: torch.Generator | None = None,
        pose_tokens: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """DDIM (pi0: Euler steps) from Gaussian noise: (B, H, A) normalized actions."""
        return self.action_expert.sample(condition, steps, state, generator, self._checked_pose_tokens(pose_tokens),
                                         **self._expert_kwargs())

    def _expert_kwargs(self) -> dict:
        """pi0's expert rotates its tokens with the backbone family's RoPE."""
        return {"rotate": self.backbone.rotate} if self.uses_prefix else {}

    def _checked_pose_tokens(self, pose_tokens: torch.Tensor | None) -> torch.Tensor | None:
        if (pose_tokens is None) != (self.object_poses is None):
            raise ValueError("this policy was built with a pose head: pass pose_tokens" if pose_tokens is None
                             else "pose_tokens given to a policy built without a pose head")
        return pose_tokens

    @staticmethod
    def selector_states(prompt_states: torch.Tensor | None) -> torch.Tensor:
        """What the pose head's classifier reads: the prompt states (B, D) as (B, 1, D)."""
        if prompt_states is None:
            raise ValueError("this policy names the objects from the prompt's state: pass prompt_states (B, D)")
        return prompt_states[:, None]

    @torch.no_grad()
    def pose_tokens(self, images, state, prompt_states: torch.Tensor | None = None,
                    instructions: list[str] | None = None, reasonings: list[str] | None = None) -> torch.Tensor:
        """The pose head: images (B, H, W, 3) uint8, raw end-effector state (B, 7), prompt
        states (B, D) (pose namer "vlm"), the instructions (B,) (namer "text"), the reasoning
        texts (B,) the queries followed (namer "reasoning") -> the DiT's pose tokens
        (B, N, D_diff) from the poses estimated in the image of the objects they name."""
        from .object_poses.layout import check_state

        head = self.object_poses
        if head is None:
            raise ValueError("this policy was built without a pose head")
        state = check_state(state)
        maps = head.maps(images)  # (B, T, 128)
        named = None
        if self.config.pose.namer == "reasoning":
            from intentionvla.core.grammar import named_pair

            if reasonings is None or len(reasonings) != len(state):
                raise ValueError("this policy's reasoning names its objects (pose namer 'reasoning'): pass one "
                                 "reasoning text per image")
            select = head.pair_selector([named_pair(text) for text in reasonings])  # (B, 2V)
            poses = head.localizer.predict(maps, torch.from_numpy(state).to(maps.device), select.to(maps.device))
            return self._pose_condition_tokens(state, poses)
        if head.namer is not None:
            from .object_poses.text_encoder import sentence_encoder

            if instructions is None or len(instructions) != len(state):
                raise ValueError("this policy names its objects from the instruction (pose namer 'text'): "
                                 "pass one instruction per image")
            named = head.name_objects(maps, list(instructions), sentence_encoder(self.config.pose.text_encoder))
        selector = None if named is not None else self.selector_states(prompt_states)
        poses = head.estimate(maps, selector, torch.from_numpy(state).to(maps.device), named)  # (B, 10)
        return self._pose_condition_tokens(state, poses)

    def _pose_condition_tokens(self, state: np.ndarray, poses: torch.Tensor) -> torch.Tensor:
        """Raw state (B, 7) + estimated raw poses (B, 10) -> pose tokens (B, N, D_diff)."""
        from .object_poses.layout import pose_condition

        condition = torch.from_numpy(pose_condition(state, poses.cpu().numpy()))  # (B, 25)
        if not torch.isfinite(condition).all():
            raise FloatingPointError("the object localizer produced non-finite poses")
        return self.object_poses.tokens(condition.to(poses.device))
