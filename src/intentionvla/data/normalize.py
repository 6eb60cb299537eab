"""Feature normalization for training and inference, from dataset statistics.

Modes (per feature):
- "mean_std": (x - mean) / std
- "min_max":  maps [min, max] to [-1, 1]
- "quantile": maps [q01, q99] to [-1, 1] (robust to outliers; openpi's choice)
- "identity": unchanged
No clipping, so `unnormalize(normalize(x)) == x` (up to float rounding). A zero spread
(a constant dimension) is replaced by `eps`. Works on numpy arrays and torch tensors
(last axis = feature dimension). Saved as JSON (`normalization.json` in checkpoints).
"""
from __future__ import annotations

import json
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from intentionvla.data.atomic import write_json

MODES = ("mean_std", "min_max", "quantile", "identity")
EPS = 1e-6


def _centre_scale(stats: Mapping[str, Any], mode: str) -> tuple[np.ndarray, np.ndarray]:
    """x_norm = (x - centre) / scale for the given mode."""
    if mode == "mean_std":
        centre, scale = np.asarray(stats["mean"]), np.asarray(stats["std"])
    elif mode in ("min_max", "quantile"):
        lo_key, hi_key = ("min", "max") if mode == "min_max" else ("q01", "q99")
        lo, hi = np.asarray(stats[lo_key]), np.asarray(stats[hi_key])
        centre, scale = (hi + lo) / 2, (hi - lo) / 2
    elif mode == "identity":
        ref = np.asarray(stats.get("mean", 0.0))
        centre, scale = np.zeros_like(ref), np.ones_like(ref)
    else:
        raise ValueError(f"unknown normalization mode {mode!r}; expected one of {MODES}")
    if not (np.all(np.isfinite(centre)) and np.all(np.isfinite(scale))):
        raise ValueError(f"normalization stats for mode {mode!r} contain non-finite values")
    return centre.astype(np.float64), np.maximum(scale.astype(np.float64), EPS)


class Normalizer:
    """Normalizes named features (e.g. "action", "observation.state")."""

    def __init__(self, stats: Mapping[str, Mapping[str, Any]], modes: Mapping[str, str]):
        missing = [k for k in modes if k not in stats]
        if missing:
            raise ValueError(f"no statistics for feature(s) {missing}; have {sorted(stats)}")
        self.modes = dict(modes)
        self.stats = {k: {s: np.asarray(v, dtype=np.float64) for s, v in stats[k].items()} for k in modes}
        self._params = {k: _centre_scale(self.stats[k], m) for k, m in self.modes.items()}

    @classmethod
    def for_actions_and_state(cls, stats: Mapping[str, Mapping[str, Any]], mode: str = "quantile") -> "Normalizer":
        """The usual policy set-up: normalize `action` and `observation.state` with `mode`."""
        return cls(stats, {"action": mode, "observation.state": mode})

    def _get(self, key: str, x: Any) -> tuple[Any, Any]:
        if key not in self._params:
            raise KeyError(f"feature {key!r} has no normalization; known: {sorted(self._params)}")
        centre, scale = self._params[key]
        if type(x).__module__.startswith("torch"):
            import torch

            return (torch.as_tensor(centre, dtype=x.dtype, device=x.device),
                    torch.as_tensor(scale, dtype=x.dtype, device=x.device))
        dtype = np.asarray(x).dtype if np.issubdtype(np.asarray(x).dtype, np.floating) else np.float64
        return centre.astype(dtype), scale.astype(dtype)

    def normalize(self, key: str, x: Any) -> Any:
        """x (..., D) in dataset units -> normalized (..., D)."""
        centre, scale = self._get(key, x)
        return (x - centre) / scale

    def unnormalize(self, key: str, x: Any) -> Any:
        """Normalized (..., D) -> dataset units (..., D)."""
        centre, scale = self._get(key, x)
        return x * scale + centre

    def to_dict(self) -> dict:
        return {
            "modes": self.modes,
            "stats": {k: {s: v.tolist() for s, v in st.items()} for k, st in self.stats.items()},
        }

    @classmethod
    def from_dict(cls, obj: Mapping[str, Any]) -> "Normalizer":
        if not isinstance(obj, Mapping) or "modes" not in obj or "stats" not in obj:
            raise ValueError("normalization data must be a dict with 'modes' and 'stats'")
        return cls(obj["stats"], obj["modes"])

    def save(self, path: str | os.PathLike) -> None:
        write_json(path, self.to_dict())

    @classmethod
    def load(cls, path: str | os.PathLike) -> "Normalizer":
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"normalization file not found: {path}")
        try:
            obj = json.loads(path.read_text())
        except json.JSONDecodeError as exc:
            raise ValueError(f"corrupt normalization file {path}: {exc}") from exc
        return cls.from_dict(obj)
