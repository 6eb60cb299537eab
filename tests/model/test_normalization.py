import numpy as np
import pytest
import torch

from intentionvla.model import FeatureStats, Normalizer


@pytest.fixture()
def stats():
    rng = np.random.default_rng(1)
    x = rng.normal(size=(500, 7)) * [0.01, 0.02, 0.03, 0.1, 0.1, 0.1, 0.5]
    x[:, 6] = rng.integers(0, 2, 500)  # binary gripper
    x[:, 3] = 0.25  # a constant dimension
    s = FeatureStats.from_data(x)
    s.std[4] = 0.0
    return x, s


@pytest.mark.parametrize("mode", ["min_max", "mean_std"])
def test_round_trip_numpy_and_torch(stats, mode):
    x, s = stats
    norm = Normalizer({"action": s}, mode)
    x32 = x.astype(np.float32)
    assert np.allclose(norm.unnormalize("action", norm.normalize("action", x32)), x32, atol=1e-6)
    t = torch.from_numpy(x32)
    assert torch.allclose(norm.unnormalize("action", norm.normalize("action", t)), t, atol=1e-6)
    assert norm.normalize("action", t).dtype == torch.float32


def test_min_max_maps_range_to_unit_interval(stats):
    x, s = stats
    n = Normalizer({"action": s}).normalize("action", x)
    keep = [0, 1, 2, 4, 5, 6]
    assert np.allclose(n[:, keep].min(0), -1) and np.allclose(n[:, keep].max(0), 1)
    assert np.allclose(Normalizer({"action": s}).unnormalize("action", np.zeros(7))[3], 0.25)


def test_json_round_trip_and_lerobot_stats(stats, tmp_path):
    _, s = stats
    norm = Normalizer({"action": s, "state": s}, "mean_std")
    norm.save(tmp_path / "n.json")
    back = Normalizer.load(tmp_path / "n.json")
    assert back.mode == "mean_std"
    assert np.array_equal(back.stats["state"].std, s.std)
    lerobot = {"action": s.to_dict(), "observation.state": s.to_dict(), "observation.images.front": {}}
    assert set(Normalizer.from_lerobot_stats(lerobot).stats) == {"action", "state"}


def test_bad_stats_and_inputs_raise(stats, tmp_path):
    _, s = stats
    with pytest.raises(ValueError, match="lack"):
        FeatureStats.from_dict({"min": [0.0], "max": [1.0]}, "action")
    with pytest.raises(ValueError, match="NaN"):
        FeatureStats.from_dict({"min": [np.nan], "max": [1.0], "mean": [0.0], "std": [1.0]})
    with pytest.raises(ValueError, match="no 'action'"):
        Normalizer.from_lerobot_stats({"observation.state": s.to_dict()})
    with pytest.raises(ValueError, match="last dimension"):
        Normalizer({"action": s}).normalize("action", np.zeros(6))
    with pytest.raises(KeyError, match="state"):
        Normalizer({"action": s}).normalize("state", np.zeros(7))
    with pytest.raises(FileNotFoundError):
        Normalizer.load(tmp_path / "missing.json")
    (tmp_path / "bad.json").write_text("{not json")
    with pytest.raises(ValueError, match="not valid JSON"):
        Normalizer.load(tmp_path / "bad.json")


def test_state_guards_keep_out_of_range_inputs_bounded_and_persist(tmp_path):
    """A 0.05 rad tilt where the data held |roll| <= 0.006 rad would normalize to ~8; the
    state's scale floor and clip keep it in range, and both survive save/load."""
    from intentionvla.model.normalization import DEFAULT_CLIP, DEFAULT_MIN_SCALE, FeatureStats, Normalizer

    states = np.zeros((100, 7))
    states[:, 3] = np.linspace(-0.006, 0.006, 100)
    states[:, 0] = np.linspace(0.1, 0.4, 100)
    stats = {"state": FeatureStats.from_data(states), "action": FeatureStats.from_data(states)}
    unguarded = Normalizer(stats)
    tilted = np.array([0.25, 0, 0, 0.05, 0, 0, 0])
    assert unguarded.normalize("state", tilted)[3] > 8
    guarded = Normalizer(stats, min_scale=DEFAULT_MIN_SCALE, clip=DEFAULT_CLIP)
    assert abs(guarded.normalize("state", tilted)[3] - 1.0) < 1e-6  # 0.05 / the 0.05 floor
    assert guarded.normalize("state", np.array([0.25, 0, 0, 3.0, 0, 0, 0]))[3] == DEFAULT_CLIP["state"]
    np.testing.assert_allclose(guarded.normalize("state", tilted)[0], unguarded.normalize("state", tilted)[0])
    # actions keep their exact [min, max] -> [-1, 1] mapping (no guard on them)
    np.testing.assert_allclose(guarded.normalize("action", states), unguarded.normalize("action", states))
    guarded.save(tmp_path / "n.json")
    again = Normalizer.load(tmp_path / "n.json")
    np.testing.assert_allclose(again.normalize("state", tilted), guarded.normalize("state", tilted))
    with pytest.raises(ValueError, match="finite"):
        Normalizer(stats, clip={"state": float("nan")})


def test_constant_dimensions_come_back_as_their_constant_whatever_the_model_says():
    """The level wrist's roll/pitch deltas are 0 in every demonstration; a diffusion head's
    residual noise there (up to +-1 after clip_sample) must not reach the robot."""
    from intentionvla.model.normalization import FeatureStats, Normalizer

    actions = np.zeros((50, 7))
    actions[:, 0] = np.linspace(-0.03, 0.03, 50)
    actions[:, 4] = 0.25  # constant, not zero
    for mode in ("min_max", "mean_std"):
        norm = Normalizer({"action": FeatureStats.from_data(actions)}, mode)
        noisy = np.full((4, 7), 0.3, dtype=np.float32)
        out = norm.unnormalize("action", noisy)
        assert (out[:, 3] == 0).all() and np.allclose(out[:, 4], 0.25)
        assert np.allclose(out[:, 0], norm.unnormalize("action", noisy[:, :1].repeat(7, 1))[:, 0])
        t = norm.unnormalize("action", torch.from_numpy(noisy))
        assert torch.all(t[:, 3] == 0) and torch.allclose(t[:, 4], torch.tensor(0.25))


def test_per_chunk_position_stats_round_trip(tmp_path):
    """Stats over (N, H, A) chunks keep one scale per chunk position (H, A)."""
    rng = np.random.default_rng(0)
    chunks = rng.normal(size=(50, 4, 3)) * np.arange(1, 5)[None, :, None]  # later positions span more
    stats = FeatureStats.from_data(chunks)
    assert stats.shape == (4, 3)
    norm = Normalizer({"action": stats}, "min_max")
    out = norm.normalize("action", chunks)
    assert np.abs(out).max() <= 1 + 1e-9 and np.isclose(np.abs(out[:, 0]).max(), 1.0)
    np.testing.assert_allclose(norm.unnormalize("action", out), chunks, atol=1e-9)
    norm.save(tmp_path / "n.json")
    again = Normalizer.load(tmp_path / "n.json")
    np.testing.assert_allclose(again.normalize("action", chunks), out)
    with pytest.raises(ValueError, match="trailing shape"):
        norm.normalize("action", chunks[:, :3])
