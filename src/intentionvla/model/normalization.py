"""Action / state normalization with dataset statistics stored in the checkpoint.

`min_max` maps [min, max] to [-1, 1] (matches DDIM's clip_sample=True); `mean_std`
standardizes. Constant dimensions (max == min or std == 0) map to a fixed value and
come back exactly. Works on numpy arrays and torch tensors alike.

Inputs can leave the range the data spanned: a wrist tilted 0.05 rad by a contact, where
the demonstrations held |roll| <= 0.006 rad, would normalize to ~8. Two per-feature
guards keep such inputs in a range the network saw: `min_scale` floors the scale (half
range or std, in the feature's units) and `clip` bounds normalized values; the defaults
(DEFAULT_MIN_SCALE, DEFAULT_CLIP) apply them to the robot state, not to actions.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from intentionvla.core.atomic import read_json, write_json

from .configuration_intentionvla import NORMALIZATION_MODES

EPS = 1e-8
Array = np.ndarray | torch.Tensor
# Our names for features -> LeRobot v3.0 feature keys in meta/stats.json.
LEROBOT_KEYS = {"action": "action", "state": "observation.state"}
DEFAULT_MIN_SCALE = {"state": 0.05}  # m for positions, rad for angles, opening fraction
DEFAULT_CLIP = {"state": 3.0}
STATS_LIMIT = 1e6  # |min|, |max|, |mean|, std of any dimension (robot units: m, rad, opening)


@dataclass
class FeatureStats:
    """Per-dimension statistics of one feature, each a float array of the feature's shape:
    (dim,) for most, (H, dim) for a chunk normalized per chunk position."""

    min: np.ndarray
    max: np.ndarray
    mean: np.ndarray
    std: np.ndarray

    @property
    def shape(self) -> tuple[int, ...]:
        return tuple(self.min.shape)

    @classmethod
    def from_dict(cls, data: dict[str, Any], name: str = "feature") -> FeatureStats:
        missing = [k for k in ("min", "max", "mean", "std") if k not in data]
        if missing:
            raise ValueError(f"normalization stats for {name!r} lack {missing}")
        arrays = {k: np.asarray(data[k], dtype=np.float64) for k in ("min", "max", "mean", "std")}
        if len({a.shape for a in arrays.values()}) != 1 or arrays["min"].ndim not in (1, 2):
            raise ValueError(f"normalization stats for {name!r} have inconsistent shapes")
        if not all(np.isfinite(a).all() for a in arrays.values()):
            raise ValueError(f"normalization stats for {name!r} contain NaN or inf")
        worst = max(float(np.abs(a).max(initial=0.0)) for a in arrays.values())
        if worst > STATS_LIMIT:  # +-1e308 is finite, but its range overflows to inf
            raise ValueError(f"normalization stats for {name!r} reach {worst:g}, beyond the bound of "
                             f"{STATS_LIMIT:g}: the range would overflow (a corrupt or foreign normalization file?)")
        if (arrays["std"] < 0).any() or (arrays["max"] < arrays["min"]).any():
            raise ValueError(f"normalization stats for {name!r} have a negative std or max below min")
        return cls(**arrays)

    @classmethod
    def from_data(cls, x: np.ndarray) -> FeatureStats:
        """Statistics over the first axis of samples x: (N, dim) -> (dim,), (N, H, dim) -> (H, dim)."""
        x = np.asarray(x, dtype=np.float64)
        x = x.reshape(len(x), -1) if x.ndim != 3 else x
        return cls(x.min(0), x.max(0), x.mean(0), x.std(0))

    def to_dict(self) -> dict[str, list]:
        return {k: getattr(self, k).tolist() for k in ("min", "max", "mean", "std")}


class Normalizer:
    """normalize / unnormalize named features ("action", "state") with stored stats."""

    def __init__(self, stats: dict[str, FeatureStats], mode: str = "min_max",
                 min_scale: dict[str, float] | None = None, clip: dict[str, float] | None = None):
        if mode not in NORMALIZATION_MODES:
            raise ValueError(f"normalization mode must be one of {list(NORMALIZATION_MODES)}, got {mode!r}")
        self.stats = stats
        self.mode = mode
        self.min_scale = {k: float(v) for k, v in (min_scale or {}).items()}
        self.clip = {k: float(v) for k, v in (clip or {}).items()}
        for name, value in [*self.min_scale.items(), *self.clip.items()]:
            if not (np.isfinite(value) and value >= 0):
                raise ValueError(f"normalization guard for {name!r} must be finite and >= 0, got {value}")

    def _scale_shift(self, name: str, like: Array) -> tuple[Array, Array]:
        """x_norm = (x - shift) / scale, per dimension."""
        if name not in self.stats:
            raise KeyError(f"no normalization stats for {name!r} (have {sorted(self.stats)})")
        s = self.stats[name]
        if self.mode == "min_max":
            half_range = (s.max - s.min) / 2
            scale = np.where(half_range < EPS, 1.0, half_range)
            shift = (s.max + s.min) / 2
        else:
            scale = np.where(s.std < EPS, 1.0, s.std)
            shift = s.mean
        scale = np.maximum(scale, self.min_scale.get(name, 0.0))
        if isinstance(like, torch.Tensor):
            return (torch.as_tensor(scale, dtype=like.dtype, device=like.device),
                    torch.as_tensor(shift, dtype=like.dtype, device=like.device))
        return scale.astype(like.dtype), shift.astype(like.dtype)

    def normalize(self, name: str, x: Array) -> Array:
        """(..., dim) raw -> (..., dim) normalized."""
        self._check_dim(name, x)
        scale, shift = self._scale_shift(name, x)
        out = (x - shift) / scale
        bound = self.clip.get(name)
        if bound is None:
            return out
        return out.clamp(-bound, bound) if isinstance(out, torch.Tensor) else np.clip(out, -bound, bound)

    def unnormalize(self, name: str, x: Array) -> Array:
        """(..., dim) normalized -> (..., dim) raw. A dimension that was constant in the data
        comes back as that constant, whatever the model put there: a policy's residual noise
        in an unused dimension (a level wrist's roll) must not become a command."""
        self._check_dim(name, x)
        scale, shift = self._scale_shift(name, x)
        out = x * scale + shift
        s = self.stats[name]
        constant = (s.max - s.min) < EPS
        if not constant.any():
            return out
        if isinstance(out, torch.Tensor):
            mask = torch.as_tensor(constant, device=out.device)
            return torch.where(mask, shift.expand_as(out), out)
        return np.where(constant, shift, out).astype(out.dtype)

    def _check_dim(self, name: str, x: Array) -> None:
        if name not in self.stats:
            return
        shape = self.stats[name].shape
        if tuple(x.shape[-len(shape):]) != shape:
            what = "last dimension" if len(shape) == 1 else "trailing shape"
            got = x.shape[-1] if len(shape) == 1 else tuple(x.shape[-len(shape):])
            want = shape[0] if len(shape) == 1 else shape
            raise ValueError(f"{name} has {what} {got}, normalization stats expect {want}")

    # ---- persistence (normalization.json) ----
    def to_dict(self) -> dict[str, Any]:
        return {"mode": self.mode, "features": {k: v.to_dict() for k, v in self.stats.items()},
                "min_scale": self.min_scale, "clip": self.clip}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Normalizer:
        if "features" not in data:
            raise ValueError("normalization data lacks 'features'")
        stats = {k: FeatureStats.from_dict(v, k) for k, v in data["features"].items()}
        return cls(stats, data.get("mode", "min_max"), data.get("min_scale"), data.get("clip"))

    def save(self, path: str | Path) -> None:
        write_json(path, self.to_dict())

    @classmethod
    def load(cls, path: str | Path) -> Normalizer:
        return cls.from_dict(read_json(path, "normalization stats"))

    @classmethod
    def from_lerobot_stats(cls, stats: dict[str, Any], mode: str = "min_max",
                           min_scale: dict[str, float] | None = DEFAULT_MIN_SCALE,
                           clip: dict[str, float] | None = DEFAULT_CLIP) -> Normalizer:
        """From a LeRobot v3.0 `meta/stats.json` dict (keys "action", "observation.state")."""
        picked = {ours: FeatureStats.from_dict(stats[theirs], theirs)
                  for ours, theirs in LEROBOT_KEYS.items() if theirs in stats}
        if "action" not in picked:
            raise ValueError("dataset stats have no 'action' entry")
        return cls(picked, mode, min_scale, clip)
