"""Feature statistics (meta/stats.json). Normalization round trips live in tests/model."""
from __future__ import annotations

import numpy as np
import pytest

from intentionvla.data.stats import (
    QUANTILE_KEYS,
    aggregate_stats,
    feature_stats,
    image_stats,
    stats_from_json,
    stats_to_json,
)


def test_feature_stats_match_numpy_and_ignore_nan():
    rng = np.random.default_rng(0)
    x = rng.normal(size=(200, 3, 2))
    x[:50, 0, 0] = np.nan
    s = feature_stats(x)
    assert QUANTILE_KEYS == ("q01", "q10", "q50", "q90", "q99")
    np.testing.assert_allclose(s["mean"], np.nanmean(x, 0))
    np.testing.assert_allclose(s["q99"], np.nanquantile(x, 0.99, axis=0))
    assert s["mean"][0, 0] == pytest.approx(x[50:, 0, 0].mean()) and s["count"].tolist() == [200]
    scalar = feature_stats(np.arange(10.0))
    assert scalar["mean"].shape == (1,) and scalar["max"][0] == 9


def test_aggregation_of_parts_equals_stats_of_whole():
    rng = np.random.default_rng(1)
    parts = [rng.normal(loc=i, size=(n, 4)) for i, n in enumerate((5, 40, 17))]
    whole = feature_stats(np.concatenate(parts))
    agg = aggregate_stats([feature_stats(p) for p in parts])
    for key in ("min", "max", "mean", "std"):
        np.testing.assert_allclose(agg[key], whole[key], rtol=1e-10)
    assert agg["count"].tolist() == [62]
    assert np.all(agg["q01"] < agg["q50"]) and np.all(agg["q50"] < agg["q99"])


def test_image_stats_are_per_channel_in_unit_range():
    frames = np.zeros((10, 32, 48, 3), np.uint8)
    frames[..., 0], frames[..., 1], frames[..., 2] = 255, 51, np.arange(48, dtype=np.uint8)[None, None, :]
    s = image_stats(frames)
    assert all(v.shape == (3, 1, 1) for k, v in s.items() if k != "count") and s["count"].tolist() == [10]
    np.testing.assert_allclose(s["mean"].ravel(), [1.0, 0.2, 23.5 / 255], atol=1e-9)
    assert s["std"][0, 0, 0] == 0 and s["max"][2, 0, 0] == pytest.approx(47 / 255)


def test_stats_json_round_trip():
    s = {"action": feature_stats(np.random.default_rng(2).normal(size=(30, 7)))}
    back = stats_from_json(stats_to_json(s))
    for key, value in s["action"].items():
        np.testing.assert_array_equal(back["action"][key], value)
