"""The object localizer's readout: each object's height and yaw from its own inputs (per-object)
or from both objects' (joint), and the split of a joint readout into a per-object one."""
import pytest
import torch
from torch.nn import functional as F

from intentionvla.model.object_poses.localizer import OBJECT_ENV_COLUMNS, ObjectLocalizer, pack_maps

GRID, OBJECTS = 8, 5
TARGET_OUT = [c for c in OBJECT_ENV_COLUMNS[0] if c not in (0, 1)]  # its height and yaw (x, y come from the ray)


def _inputs(n=6, seed=0):
    g = torch.Generator().manual_seed(seed)
    tokens = pack_maps(torch.randn(n, 6, GRID, GRID, generator=g), torch.randn(n, 2, 2 * GRID, 2 * GRID, generator=g))
    pairs = torch.randint(OBJECTS, (n, 2), generator=g)
    return tokens, torch.randn(n, 7, generator=g), F.one_hot(pairs, OBJECTS).float().flatten(1)


def _localizer(readout):
    torch.manual_seed(0)
    return ObjectLocalizer(GRID * GRID, 6 + 4 * 2, 2 * OBJECTS, width=8, hidden=16, fine_channels=2, window=4,
                           readout=readout).eval()


@pytest.mark.parametrize("readout", ["joint", "per-object"])
def test_only_a_per_object_readout_keeps_the_targets_pose_when_the_placement_changes(readout):
    """Another destination (its one-hot, so its heat map and pooled features) moves the
    target's estimated height and yaw through a joint readout, never through a per-object one."""
    localizer = _localizer(readout)
    tokens, state, selector = _inputs()
    other = selector.clone()
    other[:, OBJECTS:] = other[:, OBJECTS:].roll(1, dims=1)  # each row another placement
    with torch.no_grad():
        moved = (localizer(tokens, state, selector).env - localizer(tokens, state, other).env)[:, TARGET_OUT].abs().max()
    assert (moved == 0) if readout == "per-object" else (moved > 1e-4), float(moved)


def test_split_readout_starts_from_the_joint_weights():
    """With the joint weights on the placement's inputs at zero (in the target's probes and
    the MLP) its target outputs depend on the target's inputs only, and the split readout
    reproduces them exactly; the split localizer has the per-object one's parameters and
    refuses a second split."""
    localizer = _localizer("joint")
    first = localizer.mlp[0].weight
    width, objects = localizer.width, OBJECTS
    placement = [2, 3, *range(4 + width, 4 + 2 * width), *range(4 + 3 * width, 4 + 4 * width),
                 *range(first.shape[1] - objects, first.shape[1])]
    with torch.no_grad():
        first[:, placement] = 0
        for select in (localizer.select, localizer.fine_select):
            select.weight[:width + 1, objects:] = 0  # the target's probe on the placement's one-hot
    tokens, state, selector = _inputs()
    with torch.no_grad():
        joint = localizer(tokens, state, selector).env
        localizer.split_readout()
        split = localizer(tokens, state, selector).env
    assert localizer.readout == "per-object"
    torch.testing.assert_close(split[:, OBJECT_ENV_COLUMNS[0]], joint[:, OBJECT_ENV_COLUMNS[0]])
    assert localizer.state_dict().keys() == _localizer("per-object").state_dict().keys()
    with pytest.raises(ValueError, match="already 'per-object'"):
        localizer.split_readout()


def test_a_per_object_readout_needs_two_one_hots():
    with pytest.raises(ValueError, match="two one-hots"):
        ObjectLocalizer(GRID * GRID, 6, 5, readout="per-object")
    with pytest.raises(ValueError, match="readout must be"):
        ObjectLocalizer(GRID * GRID, 6, 4, readout="both")


@pytest.mark.parametrize("readout", ["joint", "per-object"])
def test_added_objects_leave_the_old_ones_estimates_and_are_trainable(readout):
    """add_objects grows the selector: the old objects' one-hots (padded with zeros) give the
    same estimate as before, and a new object's columns receive gradient."""
    localizer = _localizer(readout)
    tokens, state, selector = _inputs()
    with torch.no_grad():
        before = localizer(tokens, state, selector)
    localizer.add_objects(2)
    assert localizer.select.in_features == 2 * (OBJECTS + 2)
    halves = selector.view(-1, 2, OBJECTS)
    padded = torch.cat([halves, torch.zeros(halves.shape[0], 2, 2)], -1).flatten(1)
    with torch.no_grad():
        after = localizer(tokens, state, padded)
    torch.testing.assert_close(after.env, before.env)
    torch.testing.assert_close(after.heat, before.heat)
    new = F.one_hot(torch.tensor([[OBJECTS, OBJECTS + 1]]), OBJECTS + 2).float().flatten(1)
    localizer(tokens[:1], state[:1], new).env.sum().backward()
    assert localizer.select.weight.grad[:, OBJECTS].abs().sum() > 0
    with pytest.raises(ValueError, match="two one-hots"):
        localizer.add_objects(0)
