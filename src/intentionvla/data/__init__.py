"""Datasets: LeRobot v3.0 reader/writer (plain parquet + MP4 files), and feature statistics
(normalization lives with the policy: `intentionvla.model.normalization`)."""
from intentionvla.data.lerobot_v3 import (
    CODEBASE_VERSION,
    LeRobotV3Dataset,
    LeRobotV3Writer,
    episode_key,
)

__all__ = [
    "CODEBASE_VERSION",
    "LeRobotV3Dataset",
    "LeRobotV3Writer",
    "episode_key",
]
