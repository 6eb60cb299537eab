"""Delta-action bins and compact reasoning on scripted trajectories."""
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from intentionvla.annotate.motion import (
    DeltaBins, compact_reasoning, direction_phrase, episode_deltas, grasp_phases)
from intentionvla.core.grammar import is_compact

RNG = np.random.default_rng(0)
DELTAS = np.concatenate([RNG.normal(0, 0.01, (500, 3)), RNG.normal(0, 0.05, (500, 3))], axis=1)


def test_bins_are_quantiles_and_round_trip():
    bins = DeltaBins.fit(DELTAS)
    assert bins.edges.shape == (6, 17) and np.all(np.diff(bins.edges, axis=1) > 0)
    tokens = bins.encode(DELTAS)
    assert tokens.min() == 0 and tokens.max() == 15
    # quantile edges: every bin holds about 1/16 of the data
    counts = np.stack([np.bincount(tokens[:, d], minlength=16) for d in range(6)])
    assert counts.min() >= 500 / 16 - 2
    # token -> centre -> token is the identity; value -> token -> centre stays in its bin
    all_tokens = np.tile(np.arange(16)[:, None], (1, 6))
    np.testing.assert_array_equal(bins.encode(bins.decode(all_tokens)), all_tokens)
    centres = bins.decode(tokens)
    width = np.diff(bins.edges, axis=1)
    for d in range(6):
        inner = (tokens[:, d] > 0) & (tokens[:, d] < 15)
        assert np.all(np.abs(centres[inner, d] - DELTAS[inner, d]) <= width[d, tokens[inner, d]] / 2 + 1e-12)
    # serialisation is exact
    again = DeltaBins.from_json(bins.to_json())
    np.testing.assert_array_equal(again.edges, bins.edges)


def test_constant_dimension_still_has_16_bins():
    deltas = DELTAS.copy()
    deltas[:, 3] = 0.0  # e.g. a robot that never rolls
    bins = DeltaBins.fit(deltas)
    assert np.all(np.diff(bins.edges[3]) > 0)
    assert set(bins.encode(deltas)[:, 3]) <= {7, 8}


@settings(max_examples=50, deadline=None)
@given(st.lists(st.floats(-0.05, 0.05), min_size=6, max_size=6))
def test_any_delta_maps_to_valid_token(values):
    bins = DeltaBins.fit(DELTAS)
    tok = bins.encode(np.array([values]))
    assert tok.shape == (1, 6) and tok.min() >= 0 and tok.max() < 16
    np.testing.assert_array_equal(bins.encode(bins.decode(tok)), tok)


def test_bad_inputs():
    with pytest.raises(ValueError, match="non-empty"):
        DeltaBins.fit(np.zeros((0, 6)))
    with pytest.raises(ValueError, match=r"\[0, 16\)"):
        DeltaBins.fit(DELTAS).decode(np.array([[16, 0, 0, 0, 0, 0]]))


def test_episode_deltas_prefers_actions_and_wraps_angles():
    state = np.zeros((3, 7))
    state[:, 5] = [3.1, -3.1, -3.1]
    d = episode_deltas(state)
    assert d[0, 5] == pytest.approx(2 * np.pi - 6.2) and np.all(d[-1] == 0)
    action = np.ones((3, 7)) * 0.02
    np.testing.assert_allclose(episode_deltas(state, action), 0.02)


@pytest.mark.parametrize("vec,words", [
    ((0.05, 0, 0), "forward"), ((-0.05, 0, 0), "backward"), ((0, 0.05, 0), "left"),
    ((0, -0.05, 0), "right"), ((0, 0, 0.05), "up"), ((0, 0, -0.05), "down"),
    ((0.05, -0.04, 0), "forward right"), ((0.05, 0.005, 0.001), "forward"),
    ((0.004, 0.003, 0.0), ""), ((-0.03, 0.03, -0.03), "backward left down")])
def test_direction_words(vec, words):
    assert direction_phrase(np.array(vec)) == words


def scripted_pick_place():
    """Reach forward-left and down to the phone, grasp, lift, carry right to the hand,
    release. 10 Hz: (T, 3) positions, (T,) gripper."""
    a, b, c = np.array([0.3, 0.0, 0.3]), np.array([0.45, 0.15, 0.1]), np.array([0.45, -0.2, 0.25])
    reach = np.linspace(a, b, 20)
    hold = np.repeat(b[None], 5, 0)
    lift = np.linspace(b, b + [0, 0, 0.15], 10)
    carry = np.linspace(b + [0, 0, 0.15], c, 15)
    rest = np.repeat(c[None], 5, 0)
    pos = np.concatenate([reach, hold, lift, carry, rest])
    grip = np.ones(len(pos))
    grip[22:50] = 0.2  # closed on the phone from frame 22, released at frame 50
    return pos, grip


def test_compact_reasoning_follows_motion_and_task_progress():
    pos, grip = scripted_pick_place()
    texts, grasped = compact_reasoning(pos, grip, "phone", "hand", horizon=5)
    assert texts[0] == "move forward left down to phone"
    assert texts[20] == "stay at phone"  # stopped at the phone, not yet closed
    assert texts[26] == "move up to hand"  # lifting after the grasp
    assert texts[40] == "move right to hand"
    assert texts[-1] == "stay at hand"  # released: the goal stays the placement
    assert not grasped[:22].any() and grasped[22:].all()
    assert all(is_compact(t) for t in texts)


def test_grasp_phases_and_base_rotation():
    assert grasp_phases(np.array([1, 1, 0.1, 0.1, 1])).tolist() == [False, False, True, True, True]
    pos = np.linspace([0, 0, 0], [0.1, 0, 0], 6)
    yaw90 = np.array([[0, 1, 0], [-1, 0, 0], [0, 0, 1]])  # base rotated +90 deg about z
    texts, _ = compact_reasoning(pos, np.ones(6), "cup", "hand", base_rotation=yaw90)
    assert texts[0] == "move right to cup"
