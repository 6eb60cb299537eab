"""Datasets: LeRobot v3.0 reader/writer (plain parquet + MP4 files), statistics and
normalization for training."""
from intentionvla.data.lerobot_v3 import (
    CODEBASE_VERSION,
    LeRobotV3Dataset,
    LeRobotV3Writer,
    episode_key,
)
from intentionvla.data.normalize import Normalizer

__all__ = [
    "CODEBASE_VERSION",
    "LeRobotV3Dataset",
    "LeRobotV3Writer",
    "Normalizer",
    "episode_key",
]
