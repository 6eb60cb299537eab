"""pi0's action expert (model.pi0_expert): what it attends to, its block mask, and that it
learns a velocity field from the prefix it is given."""
from __future__ import annotations

import pytest
import torch

from intentionvla.model.backbone import ExpertPrefix
from intentionvla.model.pi0_expert import Pi0ActionExpert, expert_mask

LAYERS, HEADS, KV_HEADS, HEAD_DIM = 2, 4, 2, 8


def expert(state_dim: int = 3) -> Pi0ActionExpert:
    torch.manual_seed(0)
    return Pi0ActionExpert(LAYERS, HEADS, KV_HEADS, HEAD_DIM, width=32, action_dim=7, chunk_size=5,
                           state_dim=state_dim)


def prefix(batch: int, length: int, seed: int = 0, valid: list[int] | None = None) -> ExpertPrefix:
    """Random keys and values; `valid` tokens per sample (default all), text after them."""
    g = torch.Generator().manual_seed(seed)
    valid = valid or [length] * batch
    mask = torch.arange(length)[None] < torch.tensor(valid)[:, None]
    return ExpertPrefix(torch.randn(batch, LAYERS, 2, KV_HEADS, length, HEAD_DIM, generator=g), mask,
                        torch.tensor(valid)[:, None])


def test_the_block_mask_is_pi0s():
    mask = expert_mask(torch.tensor([[True, True, False]]), fixed=1, actions=2)[0, 0]
    assert mask.tolist() == [[True, True, False, True, False, False],  # the state: prefix + itself
                             [True, True, False, True, True, True],  # an action: prefix, state, actions
                             [True, True, False, True, True, True]]
    assert expert_mask(torch.ones(1, 2, dtype=torch.bool), fixed=0, actions=2)[0, 0].all()
    two = expert_mask(torch.ones(1, 1, dtype=torch.bool), fixed=2, actions=1)[0, 0]  # state + a pose token
    assert two.tolist() == [[True, True, True, False], [True, True, True, False], [True, True, True, True]]


def test_the_expert_reads_the_valid_prefix_and_nothing_else():
    model = expert()
    noisy, t, state = torch.randn(2, 5, 7), torch.rand(2), torch.randn(2, 3)
    kv = prefix(2, 6, valid=[6, 4])  # the second prefix is right-padded
    out = model(noisy, t, kv, None, state)
    assert out.shape == (2, 5, 7) and torch.isfinite(out).all()
    padded = ExpertPrefix(kv.kv.clone(), kv.mask, kv.start)
    padded.kv[1, :, 0, :, 4:], padded.kv[1, :, 1, :, 4:] = 100.0, -100.0  # behind the mask: no effect
    assert torch.allclose(model(noisy, t, padded, None, state), out, atol=1e-6)
    moved = ExpertPrefix(kv.kv + torch.tensor([0.0, 1.0]).view(1, 1, 2, 1, 1, 1), kv.mask, kv.start)
    assert ((model(noisy, t, moved, None, state) - out).abs().amax(dim=(1, 2)) > 1e-3).all()  # values matter
    assert not torch.allclose(model(noisy, t.flip(0) + 0.5, kv, None, state), out)  # the time matters
    tokens = torch.randn(2, 3, 32)
    assert not torch.allclose(model(noisy, t, kv, None, state, tokens), out)  # extra tokens are read
    with pytest.raises(ValueError, match="one per VLM layer"):
        model(noisy, t, ExpertPrefix(kv.kv[:, :1], kv.mask, kv.start), None, state)
    with pytest.raises(ValueError, match="reads a robot state"):
        model(noisy, t, kv, None, None)
    with pytest.raises(ValueError, match="chunks of 5 steps"):
        model(noisy[:, :4], t, kv, None, state)


def test_the_rotary_embedding_sees_positions_after_each_prefix():
    seen = []

    def rotate(q, k, positions):
        seen.append(positions.clone())
        return q, k

    expert()(torch.randn(2, 5, 7), torch.rand(2), prefix(2, 6, valid=[6, 4]), rotate, torch.randn(2, 3))
    assert len(seen) == LAYERS and seen[0].tolist() == [list(range(6, 12)), list(range(4, 10))]


def test_it_learns_a_velocity_field_that_follows_the_prefix():
    """Two scenes (two prefixes), one chunk each: the expert's flow-matching loss, then 10
    Euler steps from fresh noise give each scene its own chunk."""
    torch.manual_seed(0)
    model = Pi0ActionExpert(LAYERS, HEADS, KV_HEADS, HEAD_DIM, width=64, action_dim=2, chunk_size=3)
    chunks, kv = torch.randn(2, 3, 2), prefix(2, 4, seed=1)
    opt = torch.optim.Adam(model.parameters(), 2e-3)
    losses = []
    for _ in range(600):
        scene = torch.randint(2, (32,))
        loss = model.loss(kv[scene], chunks[scene])
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(loss.item())
    assert sum(losses[-50:]) < 0.3 * sum(losses[:50])
    scene = torch.tensor([0, 1] * 8)
    out = model.sample(kv[scene], generator=torch.Generator().manual_seed(0))
    right = (out - chunks[scene]).norm(dim=(1, 2))
    swapped = (out - chunks[1 - scene]).norm(dim=(1, 2))
    assert (right < swapped).all() and right.median() < 0.3 * chunks.norm(dim=(1, 2)).mean()


def test_init_noise_zero_samples_one_deterministic_chunk():
    """init_noise scales the Gaussian the Euler steps start from (the recipe's
    ddim_init_noise): 0 gives the same chunk for any generator, 1 does not."""
    kv = prefix(1, 4)
    model = Pi0ActionExpert(LAYERS, HEADS, KV_HEADS, HEAD_DIM, width=32, action_dim=2, chunk_size=3, init_noise=0.0)
    draws = [model.sample(kv, generator=torch.Generator().manual_seed(s)) for s in (0, 1)]
    assert torch.equal(draws[0], draws[1])
    model.init_noise = 1.0
    draws = [model.sample(kv, generator=torch.Generator().manual_seed(s)) for s in (0, 1)]
    assert not torch.allclose(draws[0], draws[1])
