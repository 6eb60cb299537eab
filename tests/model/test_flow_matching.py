"""Flow matching (model.flow_matching): pi0's time distribution, its noise path, and a
sampler that recovers what the learned velocity field points at."""
from __future__ import annotations

import pytest
import torch
from torch import nn

from intentionvla.model.flow_matching import (TIME_SCALE, euler_sample, flow_matching_loss, noisy_actions,
                                              sample_time)


def test_flow_times_follow_the_skewed_beta_and_are_reproducible():
    t = sample_time(40_000, torch.Generator().manual_seed(0))
    assert t.min() > 1 - TIME_SCALE and t.max() <= 1
    # b ~ Beta(1.5, 1): E[b] = 0.6, P(b > 0.5) = 1 - 0.5 ** 1.5 = 0.646 (the noisy half weighs more)
    assert abs(t.mean().item() - (TIME_SCALE * 0.6 + 1 - TIME_SCALE)) < 0.01
    assert abs((t > TIME_SCALE * 0.5 + 1 - TIME_SCALE).float().mean().item() - 0.646) < 0.01
    assert torch.allclose(t[:5], sample_time(5, torch.Generator().manual_seed(0)))


def test_the_path_runs_from_the_chunk_to_the_noise():
    actions, noise = torch.randn(3, 4, 7), torch.randn(3, 4, 7)
    assert torch.allclose(noisy_actions(actions, noise, torch.zeros(3)), actions)
    assert torch.allclose(noisy_actions(actions, noise, torch.ones(3)), noise)
    assert flow_matching_loss(noise - actions, actions, noise) == 0


@pytest.mark.parametrize("steps", [1, 10])
def test_euler_sampling_of_the_exact_field_lands_on_the_data(steps):
    """For one chunk A the field of the straight paths is (x_t - A) / t, constant along each
    path, so Euler integration from any noise ends exactly at A."""
    target = torch.randn(1, 4, 7)
    seen = []

    def field(x, t):
        seen.append(t[0].item())
        return (x - target) / t.view(-1, 1, 1)

    out = euler_sample(field, torch.randn(5, 4, 7, generator=torch.Generator().manual_seed(1)), steps)
    assert torch.allclose(out, target.expand(5, -1, -1), atol=1e-5)
    assert seen == pytest.approx([1 - k / steps for k in range(steps)])  # uniform steps from t = 1
    with pytest.raises(ValueError, match=">= 1 step"):
        euler_sample(field, torch.zeros(1, 4, 7), 0)


def test_a_small_velocity_net_learns_to_flow_noise_onto_its_chunks():
    """Overfit: 4 chunks, each told by a one-hot; the loss falls and 10 Euler steps from fresh
    noise land near the right chunk."""
    torch.manual_seed(0)
    chunks = torch.randn(4, 2, 3)  # (K, H, A)
    net = nn.Sequential(nn.Linear(4 + 6 + 1, 128), nn.GELU(), nn.Linear(128, 128), nn.GELU(), nn.Linear(128, 6))

    def velocity(x, t, which):
        return net(torch.cat([which, x.flatten(1), t[:, None]], -1)).view(-1, 2, 3)

    opt = torch.optim.Adam(net.parameters(), 3e-3)
    losses = []
    for _ in range(1500):
        k = torch.randint(4, (64,))
        noise, t = torch.randn(64, 2, 3), sample_time(64)
        loss = flow_matching_loss(velocity(noisy_actions(chunks[k], noise, t), t, torch.eye(4)[k]), chunks[k], noise)
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(loss.item())
    assert sum(losses[-100:]) < 0.2 * sum(losses[:100])
    which = torch.eye(4).repeat_interleave(8, 0)  # (32, 4)
    with torch.no_grad():
        out = euler_sample(lambda x, t: velocity(x, t, which), torch.randn(32, 2, 3))
    error = (out - chunks.repeat_interleave(8, 0)).norm(dim=(1, 2))
    assert error.median() < 0.25 * chunks.norm(dim=(1, 2)).mean()
