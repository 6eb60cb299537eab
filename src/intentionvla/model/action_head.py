"""The action expert: connector (D -> D_diff) and the DiT noise predictor.

    query states z (B, N, D) --Connector--> condition c (B, N, D_diff)
    [c; (state token); timestep token; noisy action tokens] --DiT self-attention-->
        last H tokens --MLP head--> predicted noise (B, H, A)

`ActionExpert` also owns the diffusion: `loss` (DDPM noise-prediction MSE) and `sample`
(DDIM with "trailing" spacing, so sampling starts at the last training step). Every
condition goes through it: VLM query states for the policies, privileged state or frozen
image features for the diagnostic ladder (intentionvla.ladder).
"""
from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from diffusers import DDIMScheduler, DDPMScheduler
from torch import nn


def snap_gripper(actions):
    """(..., A) unnormalized actions with the last dimension (gripper opening) set to 1 where
    it is >= 0.5 and 0 elsewhere (numpy or torch; returns a new array)."""
    out = actions.clone() if isinstance(actions, torch.Tensor) else actions.copy()
    out[..., -1] = (actions[..., -1] >= 0.5) * 1.0
    return out


MLP_RATIO = 4.0  # the connector's, the DiT's (and pi0's expert's) feed-forward width / their width
BETA_SCHEDULE = "squaredcos_cap_v2"  # the diffusion noise schedule (diffusers)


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
    """Connector + DiT (+ an optional state token) and their diffusion: everything stage 2
    trains on cached features."""

    def __init__(self, vlm_dim: int, num_queries: int, action_dim: int, chunk_size: int, width: int,
                 connector_layers: int, dit_layers: int, heads: int, mlp_ratio: float = MLP_RATIO,
                 dropout: float = 0.0, state_dim: int | None = None, num_train_timesteps: int = 100,
                 clip_sample: bool = True,
                 num_inference_steps: int = 10, init_noise: float = 1.0):
        super().__init__()
        self.chunk_size, self.action_dim, self.num_inference_steps = chunk_size, action_dim, num_inference_steps
        self.init_noise = init_noise  # scale of the Gaussian DDIM starts from (0: deterministic)
        self.connector = Connector(vlm_dim, width, num_queries, connector_layers, heads, mlp_ratio, dropout)
        self.state_proj = nn.Linear(state_dim, width) if state_dim else None
        self.dit = DiTDenoiser(action_dim, chunk_size, width, dit_layers, heads, mlp_ratio, dropout)
        # clip_sample: predicted clean actions clipped to [-1, 1] (min_max normalization's range)
        scheduler = dict(num_train_timesteps=num_train_timesteps, beta_schedule=BETA_SCHEDULE,
                         clip_sample=clip_sample, prediction_type="epsilon")
        self.train_scheduler = DDPMScheduler(**scheduler)
        self.sample_scheduler = DDIMScheduler(**scheduler, timestep_spacing="trailing")

    @classmethod
    def from_config(cls, config, vlm_dim: int) -> ActionExpert:
        """The action expert a `PolicyConfig` describes, on conditions of width `vlm_dim`."""
        return cls(
            vlm_dim=vlm_dim, num_queries=config.num_queries, action_dim=config.action_dim,
            chunk_size=config.chunk_size, width=config.diffusion_hidden, connector_layers=config.connector_layers,
            dit_layers=config.dit_layers, heads=config.num_heads,
            state_dim=config.state_dim if config.use_state else None, num_train_timesteps=config.num_train_timesteps,
            # min_max actions live in [-1, 1]; mean_std actions leave it, so are not clipped
            clip_sample=config.normalization_mode == "min_max",
            num_inference_steps=config.num_inference_steps, init_noise=config.ddim_init_noise,
        )

    def condition(self, query_feats: torch.Tensor, state: torch.Tensor | None = None,
                  extra: torch.Tensor | None = None) -> torch.Tensor:
        """(B, N, D) query states [+ (B, M, D_diff) extra condition tokens, e.g. the policy's
        pose tokens] [+ (B, S) normalized state] -> (B, N[+M][+1], D_diff)."""
        cond = self.connector(query_feats)
        if extra is not None:
            cond = torch.cat([cond, extra.float()], dim=1)
        if self.state_proj is not None:
            if state is None:
                raise ValueError("this policy was built with use_state=True: pass the robot state")
            cond = torch.cat([cond, self.state_proj(state)[:, None]], dim=1)
        return cond

    def forward(self, noisy: torch.Tensor, t: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        """Noise prediction, see DiTDenoiser.forward."""
        return self.dit(noisy, t, cond)

    def loss(self, feats: torch.Tensor, actions: torch.Tensor, n_noise_samples: int = 1,
             state: torch.Tensor | None = None, generator: torch.Generator | None = None,
             extra: torch.Tensor | None = None) -> torch.Tensor:
        """Diffusion MSE: feats (B, N, D), normalized actions (B, H, A) [, state (B, S)]
        [, extra tokens (B, M, D_diff)]; `n_noise_samples` noise draws per condition (CogACT style)."""
        want = (feats.shape[0], self.chunk_size, self.action_dim)
        if tuple(actions.shape) != want:
            raise ValueError(f"actions must have shape (B, H, A) = {want}, got {tuple(actions.shape)}")
        k = n_noise_samples
        cond = self.condition(feats.float(), state, extra).repeat_interleave(k, dim=0)  # (B*k, C, D_diff)
        clean = actions.float().repeat_interleave(k, dim=0)  # (B*k, H, A)
        noise = torch.randn(clean.shape, generator=generator, device=clean.device)
        t = torch.randint(0, self.train_scheduler.config.num_train_timesteps, (clean.shape[0],),
                          generator=generator, device=clean.device)
        noisy = self.train_scheduler.add_noise(clean, noise, t)
        return F.mse_loss(self(noisy, t, cond), noise)

    @torch.no_grad()
    def sample(self, feats: torch.Tensor, steps: int | None = None, state: torch.Tensor | None = None,
               generator: torch.Generator | None = None, extra: torch.Tensor | None = None) -> torch.Tensor:
        """DDIM from Gaussian noise: feats (B, N, D) [+ extra tokens] -> (B, H, A) normalized actions."""
        cond = self.condition(feats.float(), state, extra)
        b = feats.shape[0]
        x = torch.randn((b, self.chunk_size, self.action_dim), generator=generator, device=cond.device) * self.init_noise
        scheduler = self.sample_scheduler
        scheduler.set_timesteps(steps or self.num_inference_steps, device=cond.device)
        for t in scheduler.timesteps:
            eps = self(x, t.expand(b).to(cond.device), cond)
            x = scheduler.step(eps, t, x).prev_sample
        return x
