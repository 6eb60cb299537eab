"""pi0's action expert (the pi0 baseline, issue 14; facts from the pi0 paper): a smaller
transformer with one layer per VLM layer and the VLM's attention layout (heads, KV heads,
head width), whose tokens attend to that VLM layer's keys and values of the image +
instruction prefix (computed once, cached) and to each other:

    tokens: [state (if state_dim)] + H action tokens, width W
        action token h = MLP([Linear(noisy action h), sinusoid(t)]) + a learned embedding of step h
        (the flow time enters here; the step embedding is not pi0's, which tells the steps
        apart by RoPE alone: without it the tokens of a chunk are interchangeable)
    layer l: x += o(attention(q(norm x), keys [prefix K_l ; k(norm x)], values [prefix V_l ; v(norm x)]))
             x += MLP(norm x)
    the block mask: every token sees the valid prefix; the state sees itself; the actions see
        the state and every action (so the prefix and the state are fixed across the Euler steps)
    velocity (B, H, A) = Linear(norm x) at the action tokens

    forward(noisy (B, H, A), t (B,), state (B, S) | None, prefix [(K, V) (B, KVH, L, hd)] x layers,
            prefix_mask (B, L) bool, rotate) -> velocity (B, H, A)

`rotate(q, k, positions (B, T))` applies the VLM's rotary embedding to the expert's queries
and keys at positions after each sample's prefix (None: no rotation); it comes from the
backbone family, which owns its positions (model.backbone).
"""
from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import torch
import torch.nn.functional as F
from torch import nn

PrefixKV = Sequence[tuple[torch.Tensor, torch.Tensor]]  # per VLM layer: keys, values (B, KVH, L, hd)
Rotate = Callable[[torch.Tensor, torch.Tensor, torch.Tensor], tuple[torch.Tensor, torch.Tensor]]


def sinusoid(t: torch.Tensor, width: int, max_period: float = 100.0) -> torch.Tensor:
    """(B,) flow times in [0, 1] -> (B, width) sine / cosine features."""
    half = width // 2
    freqs = torch.exp(-math.log(max_period) * torch.arange(half, device=t.device, dtype=torch.float32) / half)
    angles = t.float()[:, None] * freqs * 2 * math.pi
    return torch.cat([angles.sin(), angles.cos()], -1)


def expert_mask(prefix_mask: torch.Tensor, has_state: bool, actions: int) -> torch.Tensor:
    """prefix_mask (B, L) bool -> (B, 1, T, L + T) bool, True = may attend: pi0's blocks
    [prefix] [state] [actions], each seeing itself and the blocks before it."""
    b, length = prefix_mask.shape
    t = actions + int(has_state)
    own = torch.ones(t, t, dtype=torch.bool, device=prefix_mask.device)
    if has_state:
        own[0, 1:] = False  # the state does not see the actions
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
    """Noisy action chunk + flow time + state, attending to the VLM's prefix -> velocity."""

    def __init__(self, num_layers: int, num_heads: int, num_kv_heads: int, head_dim: int, width: int,
                 action_dim: int, chunk_size: int, state_dim: int = 0, mlp_ratio: float = 4.0):
        super().__init__()
        if num_heads % num_kv_heads:
            raise ValueError(f"the expert's {num_heads} heads must group over {num_kv_heads} KV heads")
        self.width, self.state_dim = width, state_dim
        self.action_in = nn.Linear(action_dim, width)
        self.action_time = nn.Sequential(nn.Linear(2 * width, width), nn.SiLU(), nn.Linear(width, width))
        self.step_embedding = nn.Parameter(torch.randn(chunk_size, width) * 0.02)  # (H, W)
        self.state_in = nn.Linear(state_dim, width) if state_dim else None
        self.layers = nn.ModuleList(ExpertLayer(width, num_heads, num_kv_heads, head_dim, mlp_ratio)
                                    for _ in range(num_layers))
        self.norm = nn.RMSNorm(width)
        self.velocity_out = nn.Linear(width, action_dim)

    def forward(self, noisy: torch.Tensor, t: torch.Tensor, state: torch.Tensor | None, prefix: PrefixKV,
                prefix_mask: torch.Tensor, rotate: Rotate | None = None) -> torch.Tensor:
        """noisy (B, H, A), t (B,), state (B, S) or None, prefix: per layer (K, V) (B, KVH, L, hd),
        prefix_mask (B, L) bool -> velocity (B, H, A) fp32."""
        if len(prefix) != len(self.layers):
            raise ValueError(f"the expert has {len(self.layers)} layers, the prefix {len(prefix)}: one per VLM layer")
        if (state is None) != (self.state_in is None):
            raise ValueError(f"this expert {'reads' if self.state_in is not None else 'takes no'} a robot state")
        b, horizon, _ = noisy.shape
        if horizon != self.step_embedding.shape[0]:
            raise ValueError(f"the expert predicts chunks of {self.step_embedding.shape[0]} steps, got {horizon}")
        time = sinusoid(t, self.width)[:, None].expand(b, horizon, self.width)
        tokens = self.action_time(torch.cat([self.action_in(noisy.float()), time], -1))
        tokens = tokens + self.step_embedding  # (B, H, W)
        if self.state_in is not None:
            tokens = torch.cat([self.state_in(state.float())[:, None], tokens], 1)  # (B, 1 + H, W)
        mask = expert_mask(prefix_mask.bool(), self.state_in is not None, horizon)
        positions = prefix_mask.long().sum(1, keepdim=True) + torch.arange(tokens.shape[1], device=noisy.device)
        for layer, (keys, values) in zip(self.layers, prefix):
            tokens = layer(tokens, keys, values, mask, rotate, positions)
        return self.velocity_out(self.norm(tokens[:, -horizon:]))
