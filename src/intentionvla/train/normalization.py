"""Action / state normalization statistics for the policy checkpoint (`normalization.json`),
from the dataset's LeRobot `meta/stats.json` or from raw arrays."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from intentionvla.model.normalization import LEROBOT_KEYS, FeatureStats, Normalizer


def dataset_normalizer(root: str | Path, config) -> Normalizer:
    """Normalizer over the dataset's stats.json ("action" and "state")."""
    from intentionvla.data.lerobot_v3 import LeRobotV3Dataset

    stats = LeRobotV3Dataset(root).stats
    missing = [key for key in LEROBOT_KEYS.values() if key not in stats]
    if missing:
        raise ValueError(f"{root}/meta/stats.json lacks statistics for {missing} "
                         f"(was the dataset finalized?)")
    return Normalizer.from_lerobot_stats(stats, config.normalization_mode)


def normalizer_from_arrays(actions: np.ndarray, states: np.ndarray | None = None,
                           mode: str = "min_max") -> Normalizer:
    """Normalizer from raw samples: actions (N, 7) [, states (N, 7)]."""
    features = {"action": FeatureStats.from_data(actions)}
    if states is not None:
        features["state"] = FeatureStats.from_data(states)
    return Normalizer(features, mode)
