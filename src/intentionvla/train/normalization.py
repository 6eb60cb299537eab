"""Action / state normalization statistics for the policy checkpoint (`normalization.json`),
from the dataset's LeRobot `meta/stats.json` or from raw arrays."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from intentionvla.model.action_space import chunk_targets
from intentionvla.model.normalization import LEROBOT_KEYS, FeatureStats, Normalizer


def dataset_normalizer(root: str | Path, config, chunks: np.ndarray | None = None) -> Normalizer:
    """Normalizer over the dataset's stats.json ("action" and "state"); a policy in the
    "relative" action space normalizes its chunks per chunk position instead (a target 15
    steps ahead spans far more than the next one), from every frame's chunk: `chunks`
    (N, H, 7) when the caller has built them already, else read from the dataset."""
    from intentionvla.data.lerobot_v3 import LeRobotV3Dataset

    dataset = LeRobotV3Dataset(root)
    stats = dataset.stats
    missing = [key for key in LEROBOT_KEYS.values() if key not in stats]
    if missing:
        raise ValueError(f"{root}/meta/stats.json lacks statistics for {missing} "
                         f"(was the dataset finalized?)")
    normalizer = Normalizer.from_lerobot_stats(stats, config.normalization_mode)
    if config.action_space != "delta":
        normalizer.stats["action"] = (FeatureStats.from_data(chunks) if chunks is not None
                                      else chunk_stats(dataset, config.chunk_size, config.action_space))
    return normalizer


def chunk_stats(dataset, horizon: int, action_space: str) -> FeatureStats:
    """(H, 7) statistics, per chunk position, of every frame's training chunk of a
    `LeRobotV3Dataset`."""
    chunks = []
    for episode in range(dataset.num_episodes):
        frames = dataset.episode_frames(episode)
        chunks.append(chunk_targets(frames["action"], frames["observation.state"][:, :3], horizon, action_space))
    return FeatureStats.from_data(np.concatenate(chunks))


def normalizer_from_arrays(actions: np.ndarray, states: np.ndarray | None = None,
                           mode: str = "min_max") -> Normalizer:
    """Normalizer from raw samples: actions (N, 7) [, states (N, 7)]."""
    features = {"action": FeatureStats.from_data(actions)}
    if states is not None:
        features["state"] = FeatureStats.from_data(states)
    return Normalizer(features, mode)
