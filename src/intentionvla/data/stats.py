"""Feature statistics in LeRobot's stats.json layout.

Each feature maps to {"min", "max", "mean", "std", "count", "q01", "q10", "q50", "q90",
"q99"}: arrays of the feature's shape, `count` of shape (1,). Image/video features get
per-channel stats of shape (3, 1, 1) with pixel values scaled to [0, 1], as LeRobot
writes them. NaN entries (missing ground-truth boxes) are ignored.
"""
from __future__ import annotations

import warnings
from collections.abc import Sequence

import numpy as np

QUANTILES = (0.01, 0.10, 0.50, 0.90, 0.99)
QUANTILE_KEYS = tuple(f"q{round(q * 100):02d}" for q in QUANTILES)  # q01 ... q99
Stats = dict[str, np.ndarray]


def feature_stats(values: np.ndarray) -> Stats:
    """Exact stats over axis 0 of `values` (N, *shape) -> arrays of `shape` (NaN ignored)."""
    x = np.asarray(values, dtype=np.float64)
    if x.ndim == 1:
        x = x[:, None]  # scalar feature -> shape (1,)
    if x.shape[0] == 0:
        raise ValueError("cannot compute statistics of an empty feature")
    with warnings.catch_warnings():  # an all-NaN element (an empty box slot) stays NaN
        warnings.simplefilter("ignore", RuntimeWarning)
        stats = {
            "min": np.nanmin(x, axis=0),
            "max": np.nanmax(x, axis=0),
            "mean": np.nanmean(x, axis=0),
            "std": np.nanstd(x, axis=0),
            "count": np.array([x.shape[0]]),
        }
        for key, q in zip(QUANTILE_KEYS, np.nanquantile(x, QUANTILES, axis=0), strict=True):
            stats[key] = q
    return stats


def image_stats(frames: np.ndarray, max_frames: int = 32, max_side: int = 128) -> Stats:
    """Per-channel stats (3, 1, 1) in [0, 1] of `frames` (T, H, W, 3) uint8.

    Frames and pixels are subsampled evenly (at most `max_frames` frames, strided to about
    `max_side` pixels a side), like LeRobot's sampled image statistics.
    """
    if frames.ndim != 4 or frames.shape[-1] != 3:
        raise ValueError(f"image stats need (T, H, W, 3) frames, got {frames.shape}")
    t, h, w, _ = frames.shape
    keep = np.unique(np.linspace(0, t - 1, min(t, max_frames)).round().astype(int))
    stride = max(1, max(h, w) // max_side)
    pixels = frames[keep, ::stride, ::stride].reshape(-1, 3) / 255.0  # (N, 3)
    stats = {k: v.reshape(3, 1, 1) for k, v in feature_stats(pixels).items() if k != "count"}
    stats["count"] = np.array([t])  # the frames these stats describe (weights aggregation)
    return stats


def aggregate_stats(per_part: Sequence[Stats]) -> Stats:
    """Combine stats of disjoint parts (e.g. episodes) of one feature.

    min/max/mean/std are exact (parallel variance); quantiles are count-weighted means of
    the parts' quantiles (an approximation, LeRobot's choice too).
    """
    if not per_part:
        raise ValueError("no statistics to aggregate")
    counts = np.array([float(s["count"][0]) for s in per_part])
    total = counts.sum()
    w = (counts / total).reshape(-1, *([1] * np.ndim(per_part[0]["mean"])))
    means = np.stack([s["mean"] for s in per_part])
    mean = (w * means).sum(0)
    var = (w * (np.stack([s["std"] for s in per_part]) ** 2 + (means - mean) ** 2)).sum(0)
    out = {
        "min": np.min(np.stack([s["min"] for s in per_part]), axis=0),
        "max": np.max(np.stack([s["max"] for s in per_part]), axis=0),
        "mean": mean,
        "std": np.sqrt(var),
        "count": np.array([int(total)]),
    }
    for key in QUANTILE_KEYS:
        out[key] = (w * np.stack([s[key] for s in per_part])).sum(0)
    return out


def stats_to_json(stats: dict[str, Stats]) -> dict:
    """{feature: {stat: array}} -> nested lists (JSON-able)."""
    return {f: {k: np.asarray(v).tolist() for k, v in s.items()} for f, s in stats.items()}


def stats_from_json(obj: dict) -> dict[str, Stats]:
    """Inverse of `stats_to_json`: nested lists -> float64 arrays (count int64)."""
    return {
        f: {k: np.asarray(v, dtype=np.int64 if k == "count" else np.float64) for k, v in s.items()}
        for f, s in obj.items()
    }
