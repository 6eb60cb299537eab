"""pi0's action expert (the pi0 baseline, issue 14; facts from the pi0 paper): a smaller
transformer with one layer per VLM layer and the VLM's attention layout (heads, KV heads,
head width), whose tokens attend to that VLM layer's keys and values of the image +
instruction prefix (computed once, cached) and to each other, trained by flow matching
(model.flow_matching) and sampled with 10 Euler steps:

    tokens: [state (if state_dim)] + [extra condition tokens, e.g. object_poses' pose
        tokens] + H action tokens, width W
        action token h = MLP([Linear(noisy action h), sinusoid(t)]) + a learned embedding of step h
        (the flow time enters here; the step embedding is not pi0's, which tells the steps
        apart by RoPE alone: without it the tokens of a chunk are interchangeable)
    layer l: x += o(attention(q(norm x), keys [prefix K_l ; k(norm x)], values [prefix V_l ; v(norm x)]))
             x += MLP(norm x)
    the block mask: every token sees the valid prefix; the fixed tokens (state, extra) see
        each other; the actions see them and every action (so the prefix and the fixed
        tokens are the same at every Euler step)
    velocity (B, H, A) = Linear(norm x) at the action tokens

    forward(noisy (B, H, A), t (B,), prefix: ExpertPrefix, rotate, state (B, S) | None,
            extra (B, M, W) | None) -> velocity (B, H, A)
    loss(prefix, actions, n_noise_samples, state, generator, extra, rotate) -> flow-matching MSE
    sample(prefix, steps, state, generator, extra, rotate) -> (B, H, A) normalized actions

`rotate(q, k, positions (B, T))` is the backbone family's rotary embedding (model.backbone),
applied to the expert's queries and keys at text positions after each sample's prefix
(`prefix.start` on); None: no rotation.
"""
from __future__ import annotations

import math
from collections.abc import Callable

import torch
import torch.nn.functional as F
from torch import nn

from .action_head import MLP_RATIO
from .backbone import ExpertPrefix, attention_layout
from .flow_matching import SAMPLE_STEPS, euler_sample, flow_matching_loss, noisy_actions, sample_time

Rotate = Callable[[torch.Tensor, torch.Tensor, torch.Tensor], tuple[torch.Tensor, torch.Tensor]]


def sinusoid(t: torch.Tensor, width: int, max_period: float = 100.0) -> torch.Tensor:
    """(B,) flow times in [0, 1] -> (B, width) sine / cosine features."""
    half = width // 2
    freqs = torch.exp(-math.log(max_period) * torch.arange(half, device=t.device, dtype=torch.float32) / half)
    angles = t.float()[:, None] * freqs * 2 * math.pi
    return torch.cat([angles.sin(), angles.cos()], -1)


def expert_mask(prefix_mask: torch.Tensor, fixed: int, actions: int) -> torch.Tensor:
    """prefix_mask (B, L) bool -> (B, 1, T, L + T) bool, True = may attend: pi0's blocks
    [prefix] [`fixed` tokens: state, extra] [actions], each seeing itself and the blocks before it."""
    b, length = prefix_mask.shape
    t = actions + fixed
    own = torch.ones(t, t, dtype=torch.bool, device=prefix_mask.device)
    own[:fixed, fixed:] = False  # the fixed tokens do not see the actions
    return torch.cat([prefix_mask[:, None, None, :].expand(b, 1, t, length), own.expand(b, 1, t, t)], -1)


class ExpertLayer(nn.Module):
    def __init__(self, width: int, num_heads: int, num_kv_heads: int, head_dim: int, mlp_ratio: float):
        super().__init__()
        self.num_heads, self.num_kv_heads, self.head_dim = num_heads, num_kv_heads, head_dim
        self.norm1, self.norm2 = nn.RMSNorm(width), nn.RMSNorm(width)
        self.q = nn.Linear(width, num_heads * head_dim, bias=False)
        self.k = nn.Linear(width, num_kv_heads * head_dim, bias=False)
        self.v = nn.Linear(width, num_kv_heads * head_dim, bias=False)
        self.o = nn.Linear(num_heads * head_dim, width, bias=False)
        hidden = int(width * mlp_ratio)
        self.mlp = nn.Sequential(nn.Linear(width, hidden), nn.GELU(approximate="tanh"), nn.Linear(hidden, width))

    def forward(self, x: torch.Tensor, prefix_k: torch.Tensor, prefix_v: torch.Tensor, mask: torch.Tensor,
                rotate: Rotate | None, positions: torch.Tensor) -> torch.Tensor:
        b, t, _ = x.shape
        h = self.norm1(x)
        q = self.q(h).view(b, t, self.num_heads, self.head_dim).transpose(1, 2)  # (B, H, T, hd)
        k = self.k(h).view(b, t, self.num_kv_heads, self.head_dim).transpose(1, 2)  # (B, KVH, T, hd)
        v = self.v(h).view(b, t, self.num_kv_heads, self.head_dim).transpose(1, 2)
        if rotate is not None:
            q, k = rotate(q, k, positions)
        keys = torch.cat([prefix_k.to(k.dtype), k], 2)  # (B, KVH, L + T, hd)
        values = torch.cat([prefix_v.to(v.dtype), v], 2)
        attended = F.scaled_dot_product_attention(q, keys, values, attn_mask=mask,
                                                  enable_gqa=self.num_heads != self.num_kv_heads)
        x = x + self.o(attended.transpose(1, 2).reshape(b, t, -1))
        return x + self.mlp(self.norm2(x))


class Pi0ActionExpert(nn.Module):
    """Noisy action chunk + flow time + state (+ extra tokens), attending to the VLM's
    prefix -> velocity; and its flow matching (loss, sample)."""

    def __init__(self, num_layers: int, num_heads: int, num_kv_heads: int, head_dim: int, width: int,
                 action_dim: int, chunk_size: int, state_dim: int = 0, mlp_ratio: float = MLP_RATIO,
                 num_inference_steps: int = SAMPLE_STEPS, clip_sample: bool = False, init_noise: float = 1.0):
        super().__init__()
        if num_heads % num_kv_heads:
            raise ValueError(f"the expert's {num_heads} heads must group over {num_kv_heads} KV heads")
        self.width, self.state_dim, self.action_dim = width, state_dim, action_dim
        self.num_inference_steps = num_inference_steps
        self.clip_sample = clip_sample  # sampled chunks clipped to [-1, 1] (min_max normalization's range)
        self.init_noise = init_noise  # scale of the Gaussian the Euler steps start from (0: deterministic)
        self.action_in = nn.Linear(action_dim, width)
        self.action_time = nn.Sequential(nn.Linear(2 * width, width), nn.SiLU(), nn.Linear(width, width))
        self.step_embedding = nn.Parameter(torch.randn(chunk_size, width) * 0.02)  # (H, W)
        self.state_in = nn.Linear(state_dim, width) if state_dim else None
        self.layers = nn.ModuleList(ExpertLayer(width, num_heads, num_kv_heads, head_dim, mlp_ratio)
                                    for _ in range(num_layers))
        self.norm = nn.RMSNorm(width)
        self.velocity_out = nn.Linear(width, action_dim)

    @classmethod
    def from_config(cls, config, language_model: nn.Module) -> Pi0ActionExpert:
        """The expert a `PolicyConfig` describes (width diffusion_hidden, MLP_RATIO), with
        the attention layout of the VLM decoder stack `language_model`."""
        layers, heads, kv_heads, head_dim = attention_layout(language_model)
        return cls(layers, heads, kv_heads, head_dim, config.diffusion_hidden, config.action_dim,
                   config.chunk_size, config.state_dim if config.use_state else 0, MLP_RATIO,
                   config.num_inference_steps, clip_sample=config.normalization_mode == "min_max",
                   init_noise=config.ddim_init_noise)

    @property
    def chunk_size(self) -> int:
        return self.step_embedding.shape[0]

    def forward(self, noisy: torch.Tensor, t: torch.Tensor, prefix: ExpertPrefix, rotate: Rotate | None = None,
                state: torch.Tensor | None = None, extra: torch.Tensor | None = None) -> torch.Tensor:
        """noisy (B, H, A), t (B,), prefix (B samples), state (B, S) or None, extra (B, M, W)
        or None -> velocity (B, H, A) fp32."""
        if prefix.num_layers != len(self.layers):
            raise ValueError(f"the expert has {len(self.layers)} layers, the prefix {prefix.num_layers}: "
                             f"one per VLM layer")
        if (state is None) != (self.state_in is None):
            raise ValueError(f"this expert {'reads' if self.state_in is not None else 'takes no'} a robot state")
        b, horizon, _ = noisy.shape
        if horizon != self.chunk_size:
            raise ValueError(f"the expert predicts chunks of {self.chunk_size} steps, got {horizon}")
        time = sinusoid(t, self.width)[:, None].expand(b, horizon, self.width)
        tokens = self.action_time(torch.cat([self.action_in(noisy.float()), time], -1))
        fixed = [] if extra is None else [extra.float()]  # (B, M, W)
        if self.state_in is not None:
            fixed.insert(0, self.state_in(state.float())[:, None])  # (B, 1, W)
        tokens = torch.cat([*fixed, tokens + self.step_embedding], 1)  # (B, F + H, W)
        mask = expert_mask(prefix.mask, tokens.shape[1] - horizon, horizon)
        positions = prefix.start + torch.arange(tokens.shape[1], device=noisy.device)  # (B, F + H)
        for index, layer in enumerate(self.layers):
            tokens = layer(tokens, *prefix.layer(index), mask, rotate, positions)
        return self.velocity_out(self.norm(tokens[:, -horizon:]))

    def loss(self, prefix: ExpertPrefix, actions: torch.Tensor, n_noise_samples: int = 1,
             state: torch.Tensor | None = None, generator: torch.Generator | None = None,
             extra: torch.Tensor | None = None, rotate: Rotate | None = None) -> torch.Tensor:
        """Flow-matching MSE: normalized actions (B, H, A), `n_noise_samples` (noise, time)
        draws per prefix."""
        want = (len(prefix), self.chunk_size, self.action_dim)
        if tuple(actions.shape) != want:
            raise ValueError(f"actions must have shape (B, H, A) = {want}, got {tuple(actions.shape)}")
        if n_noise_samples > 1:  # k draws per prefix; one draw needs no copy of the (large) prefix
            rows = torch.arange(len(prefix), device=actions.device).repeat_interleave(n_noise_samples)
            prefix, actions = prefix[rows], actions[rows]
            state, extra = (None if x is None else x[rows] for x in (state, extra))
        clean = actions.float()  # (B*k, H, A)
        noise = torch.randn(clean.shape, generator=generator, device=clean.device)
        t = sample_time(clean.shape[0], generator, clean.device)
        velocity = self(noisy_actions(clean, noise, t), t, prefix, rotate, state, extra)
        return flow_matching_loss(velocity, clean, noise)

    @torch.no_grad()
    def sample(self, prefix: ExpertPrefix, steps: int | None = None, state: torch.Tensor | None = None,
               generator: torch.Generator | None = None, extra: torch.Tensor | None = None,
               rotate: Rotate | None = None) -> torch.Tensor:
        """Euler steps from Gaussian noise (scaled by init_noise) -> (B, H, A) normalized actions."""
        device = prefix.kv.device
        noise = torch.randn((len(prefix), self.chunk_size, self.action_dim), generator=generator,
                            device=device) * self.init_noise
        chunk = euler_sample(lambda x, t: self(x, t, prefix, rotate, state, extra), noise,
                             steps or self.num_inference_steps)
        return chunk.clamp(-1, 1) if self.clip_sample else chunk
