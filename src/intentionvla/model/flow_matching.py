"""Flow matching, the pi0 baseline's generative objective (facts from the pi0 paper; the
IntentionVLA DiT keeps diffusers' DDPM / DDIM, model.action_head):

    x_t = t * noise + (1 - t) * actions      t = 1: pure noise, t = 0: the action chunk
    the velocity the expert learns: u = noise - actions   (dx_t/dt along the straight path)
    t = s * b + (1 - s), b ~ Beta(1.5, 1), s = 0.999: skewed towards the noisy end
    sampling: 10 Euler steps from t = 1 to t = 0 (diffusers' FlowMatchEulerDiscreteScheduler
    with uniform sigmas 1, 0.9, ..., 0.1)

    sample_time(B) -> (B,) t;  noisy_actions(actions, noise, t) -> x_t
    flow_matching_loss(velocity, actions, noise) -> scalar
    euler_sample(velocity_fn(x_t, t) -> velocity, noise, steps) -> actions
"""
from __future__ import annotations

from collections.abc import Callable

import numpy as np
import torch
import torch.nn.functional as F

TIME_ALPHA = 1.5  # b ~ Beta(TIME_ALPHA, 1)
TIME_SCALE = 0.999  # s: t stays above 1 - s, where the path is the chunk itself
SAMPLE_STEPS = 10


def sample_time(batch: int, generator: torch.Generator | None = None, device: torch.device | str | None = None
                ) -> torch.Tensor:
    """(B,) flow times in (1 - s, 1]: b ~ Beta(1.5, 1) by its inverse CDF (u ** (1 / 1.5)),
    so that a torch generator makes them reproducible."""
    u = torch.rand(batch, generator=generator, device=device)
    return TIME_SCALE * u.pow(1 / TIME_ALPHA) + (1 - TIME_SCALE)


def noisy_actions(actions: torch.Tensor, noise: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
    """actions, noise (B, H, A), t (B,) -> x_t (B, H, A) on the straight path between them."""
    t = t.view(-1, *([1] * (actions.dim() - 1)))
    return t * noise + (1 - t) * actions


def flow_matching_loss(velocity: torch.Tensor, actions: torch.Tensor, noise: torch.Tensor) -> torch.Tensor:
    """Mean squared error of the predicted velocity (B, H, A) against noise - actions."""
    return F.mse_loss(velocity.float(), (noise - actions).float())


def euler_sample(velocity_fn: Callable[[torch.Tensor, torch.Tensor], torch.Tensor], noise: torch.Tensor,
                 steps: int = SAMPLE_STEPS) -> torch.Tensor:
    """Integrate dx/dt = velocity_fn(x_t, t (B,)) from x_1 = noise (B, H, A) to t = 0 in
    `steps` uniform Euler steps -> the action chunk (B, H, A)."""
    from diffusers import FlowMatchEulerDiscreteScheduler

    if steps < 1:
        raise ValueError(f"euler_sample needs >= 1 step, got {steps}")
    scheduler = FlowMatchEulerDiscreteScheduler()
    scheduler.set_timesteps(sigmas=np.linspace(1.0, 1.0 / steps, steps).tolist(), device=noise.device)
    x = noise
    for sigma, timestep in zip(scheduler.sigmas[:-1], scheduler.timesteps):
        t = sigma.to(noise.dtype).expand(noise.shape[0])
        x = scheduler.step(velocity_fn(x, t), timestep, x).prev_sample.to(noise.dtype)  # x + (t_next - t) v
    return x
