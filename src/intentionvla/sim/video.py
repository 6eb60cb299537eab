"""MP4 files of rollouts (H.264, yuv420p), on the dataset's encoder and decoder."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from intentionvla.data.video import decode_video, encode_video


def write_mp4(path: str | Path, frames: np.ndarray | list[np.ndarray], fps: int = 10, crf: int = 23) -> Path:
    """Write (T, H, W, 3) uint8 RGB frames to `path` atomically; odd sides are padded
    (yuv420p needs even ones)."""
    frames = np.asarray(frames)
    if frames.ndim != 4 or frames.shape[-1] != 3 or frames.dtype != np.uint8 or len(frames) == 0:
        raise ValueError(f"frames must be a non-empty (T, H, W, 3) uint8 array, got {frames.shape} {frames.dtype}")
    if frames.shape[1] % 2 or frames.shape[2] % 2:
        frames = np.pad(frames, ((0, 0), (0, frames.shape[1] % 2), (0, frames.shape[2] % 2), (0, 0)), mode="edge")
    encode_video(path, frames, fps, crf=crf)
    return Path(path)


def read_mp4(path: str | Path) -> np.ndarray:
    """(T, H, W, 3) uint8 RGB frames of an MP4 file."""
    return decode_video(path)[0]
