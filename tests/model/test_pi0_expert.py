"""pi0's action expert (model.pi0_expert): what it attends to, its block mask, and that it
learns a velocity field from the prefix it is given."""
from __future__ import annotations

import pytest
import torch

from intentionvla.model.flow_matching import euler_sample, flow_matching_loss, noisy_actions, sample_time
from intentionvla.model.pi0_expert import Pi0ActionExpert, expert_mask

LAYERS, HEADS, KV_HEADS, HEAD_DIM = 2, 4, 2, 8


def expert(state_dim: int = 3) -> Pi0ActionExpert:
    torch.manual_seed(0)
    return Pi0ActionExpert(LAYERS, HEADS, KV_HEADS, HEAD_DIM, width=32, action_dim=7, chunk_size=5,
                           state_dim=state_dim)


def prefix(batch: int, length: int, seed: int = 0) -> list[tuple[torch.Tensor, torch.Tensor]]:
    g = torch.Generator().manual_seed(seed)
    return [(torch.randn(batch, KV_HEADS, length, HEAD_DIM, generator=g),
             torch.randn(batch, KV_HEADS, length, HEAD_DIM, generator=g)) for _ in range(LAYERS)]


def test_the_block_mask_is_pi0s():
    mask = expert_mask(torch.tensor([[True, True, False]]), has_state=True, actions=2)[0, 0]
    assert mask.tolist() == [[True, True, False, True, False, False],  # the state: prefix + itself
                             [True, True, False, True, True, True],  # an action: prefix, state, actions
                             [True, True, False, True, True, True]]
    assert expert_mask(torch.ones(1, 2, dtype=torch.bool), has_state=False, actions=2)[0, 0].all()


def test_the_expert_reads_the_valid_prefix_and_nothing_else():
    model = expert()
    noisy, t, state = torch.randn(2, 5, 7), torch.rand(2), torch.randn(2, 3)
    mask = torch.tensor([[True] * 6, [True] * 4 + [False] * 2])  # the second prefix is right-padded
    kv = prefix(2, 6)
    out = model(noisy, t, state, kv, mask)
    assert out.shape == (2, 5, 7) and torch.isfinite(out).all()
    padded = [(k.clone(), v.clone()) for k, v in kv]
    for k, v in padded:
        k[1, :, 4:], v[1, :, 4:] = 100.0, -100.0  # behind the mask: no effect
    assert torch.allclose(model(noisy, t, state, padded, mask), out, atol=1e-6)
    moved = [(k.clone(), v + 1.0) for k, v in kv]  # the valid prefix: an effect, on every sample
    assert ((model(noisy, t, state, moved, mask) - out).abs().amax(dim=(1, 2)) > 1e-3).all()
    assert not torch.allclose(model(noisy, t.flip(0) + 0.5, state, kv, mask), out)  # the time matters
    with pytest.raises(ValueError, match="one per VLM layer"):
        model(noisy, t, state, kv[:1], mask)
    with pytest.raises(ValueError, match="reads a robot state"):
        model(noisy, t, None, kv, mask)
    with pytest.raises(ValueError, match="chunks of 5 steps"):
        model(noisy[:, :4], t, state, kv, mask)


def test_the_rotary_hook_sees_positions_after_each_prefix():
    seen = []

    def rotate(q, k, positions):
        seen.append(positions.clone())
        return q, k

    mask = torch.tensor([[True] * 6, [True] * 4 + [False] * 2])
    expert()(torch.randn(2, 5, 7), torch.rand(2), torch.randn(2, 3), prefix(2, 6), mask, rotate)
    assert len(seen) == LAYERS and seen[0].tolist() == [list(range(6, 12)), list(range(4, 10))]


def test_it_learns_a_velocity_field_that_follows_the_prefix():
    """Two scenes (two prefixes), one chunk each: flow matching through the expert, then 10
    Euler steps from fresh noise give each scene its own chunk."""
    torch.manual_seed(0)
    model = Pi0ActionExpert(LAYERS, HEADS, KV_HEADS, HEAD_DIM, width=64, action_dim=2, chunk_size=3)
    chunks, kv = torch.randn(2, 3, 2), prefix(2, 4, seed=1)
    mask = torch.ones(2, 4, dtype=torch.bool)
    opt = torch.optim.Adam(model.parameters(), 2e-3)
    losses = []
    for _ in range(600):
        scene = torch.randint(2, (32,))
        noise, t = torch.randn(32, 3, 2), sample_time(32)
        batch_kv = [(k[scene], v[scene]) for k, v in kv]
        velocity = model(noisy_actions(chunks[scene], noise, t), t, None, batch_kv, mask[scene])
        loss = flow_matching_loss(velocity, chunks[scene], noise)
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(loss.item())
    assert sum(losses[-50:]) < 0.3 * sum(losses[:50])
    scene = torch.tensor([0, 1] * 8)
    with torch.no_grad():
        out = euler_sample(lambda x, t: model(x, t, None, [(k[scene], v[scene]) for k, v in kv], mask[scene]),
                           torch.randn(16, 3, 2))
    right = (out - chunks[scene]).norm(dim=(1, 2))
    swapped = (out - chunks[1 - scene]).norm(dim=(1, 2))
    assert (right < swapped).all() and right.median() < 0.3 * chunks.norm(dim=(1, 2)).mean()
