"""The action expert: connector (D -> D_diff) and the DiT noise predictor.

    query states z (B, N, D) --Connector--> condition c (B, N, D_diff)
    [c; (state token); timestep token; noisy action tokens] --DiT self-attention-->
        last H tokens --MLP head--> predicted noise (B, H, A)
"""
from __future__ import annotations

import math

import torch
from torch import nn


def transformer_stack(width: int, layers: int, heads: int, mlp_ratio: float, dropout: float) -> nn.TransformerEncoder:
    """Pre-norm bidirectional transformer, (B, T, width) -> (B, T, width), final LayerNorm."""
    layer = nn.TransformerEncoderLayer(
        width, heads, int(width * mlp_ratio), dropout, activation="gelu", batch_first=True, norm_first=True
    )
    return nn.TransformerEncoder(layer, layers, norm=nn.LayerNorm(width), enable_nested_tensor=False)


def timestep_embedding(t: torch.Tensor, dim: int, max_period: float = 10000.0) -> torch.Tensor:
    """Sinusoidal embedding of diffusion steps: (B,) -> (B, dim)."""
    half = dim // 2
    freqs = torch.exp(-math.log(max_period) * torch.arange(half, device=t.device, dtype=torch.float32) / half)
    args = t.float()[:, None] * freqs[None]  # (B, half)
    return torch.cat([torch.cos(args), torch.sin(args)], dim=-1)


class Connector(nn.Module):
    """4-layer transformer refining query states into diffusion conditions."""

    def __init__(self, in_dim: int, width: int, num_tokens: int, layers: int, heads: int,
                 mlp_ratio: float, dropout: float):
        super().__init__()
        self.proj = nn.Linear(in_dim, width)
        self.pos = nn.Parameter(torch.zeros(num_tokens, width))
        self.blocks = transformer_stack(width, layers, heads, mlp_ratio, dropout)

    def forward(self, z: torch.Tensor) -> torch.Tensor:
        """(B, N, D) -> (B, N, D_diff)."""
        return self.blocks(self.proj(z) + self.pos)


class DiTDenoiser(nn.Module):
    """Predicts the noise in a noisy action chunk given conditions and the timestep."""

    def __init__(self, action_dim: int, chunk_size: int, width: int, layers: int, heads: int,
                 mlp_ratio: float, dropout: float):
        super().__init__()
        self.width = width
        self.action_in = nn.Linear(action_dim, width)
        self.action_pos = nn.Parameter(torch.zeros(chunk_size, width))
        self.time_mlp = nn.Sequential(nn.Linear(width, width), nn.SiLU(), nn.Linear(width, width))
        self.blocks = transformer_stack(width, layers, heads, mlp_ratio, dropout)
        self.head = nn.Sequential(nn.Linear(width, width), nn.GELU(), nn.Linear(width, action_dim))
        nn.init.normal_(self.action_pos, std=0.02)

    def forward(self, noisy: torch.Tensor, t: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        """noisy (B, H, A), t (B,), cond (B, C, D_diff) -> predicted noise (B, H, A)."""
        h = noisy.shape[1]
        time_tok = self.time_mlp(timestep_embedding(t, self.width))[:, None]  # (B, 1, D_diff)
        act_tok = self.action_in(noisy) + self.action_pos[:h]  # (B, H, D_diff)
        x = self.blocks(torch.cat([cond, time_tok, act_tok], dim=1))  # (B, C+1+H, D_diff)
        return self.head(x[:, -h:])


class ActionExpert(nn.Module):
    """Connector + DiT (+ an optional state token): everything stage 2 trains on cached features."""

    def __init__(self, vlm_dim: int, num_queries: int, action_dim: int, chunk_size: int, width: int,
                 connector_layers: int, dit_layers: int, heads: int, mlp_ratio: float, dropout: float,
                 state_dim: int | None = None):
        super().__init__()
        self.connector = Connector(vlm_dim, width, num_queries, connector_layers, heads, mlp_ratio, dropout)
        self.state_proj = nn.Linear(state_dim, width) if state_dim else None
        self.dit = DiTDenoiser(action_dim, chunk_size, width, dit_layers, heads, mlp_ratio, dropout)

    def condition(self, query_feats: torch.Tensor, state: torch.Tensor | None = None) -> torch.Tensor:
        """(B, N, D) query states [+ (B, S) normalized state] -> (B, N[+1], D_diff)."""
        cond = self.connector(query_feats)
        if self.state_proj is not None:
            if state is None:
                raise ValueError("this policy was built with use_state=True: pass the robot state")
            cond = torch.cat([cond, self.state_proj(state)[:, None]], dim=1)
        return cond

    def forward(self, noisy: torch.Tensor, t: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        """Noise prediction, see DiTDenoiser.forward."""
        return self.dit(noisy, t, cond)
