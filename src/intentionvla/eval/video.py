"""Rollout videos (H.264 mp4 through PyAV), written atomically."""
from __future__ import annotations

import os
import tempfile
from pathlib import Path
from typing import Sequence

import av
import numpy as np


def video_name(suite: str, task: str, seed: int, success: bool) -> str:
    return f"{suite}__{task}__seed{seed}__{'success' if success else 'fail'}.mp4"


def write_video(path: str | os.PathLike, frames: Sequence[np.ndarray], fps: int = 10) -> None:
    """frames: (H, W, 3) uint8 RGB each, even H and W (yuv420p)."""
    if not frames:
        raise ValueError(f"no frames to write to {path}")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.stem}.", suffix=".mp4")
    os.close(fd)
    try:
        with av.open(tmp, mode="w", format="mp4") as container:
            stream = container.add_stream("libx264", rate=fps)
            stream.height, stream.width = frames[0].shape[:2]
            stream.pix_fmt = "yuv420p"
            stream.options = {"crf": "23", "preset": "veryfast"}
            for frame in frames:
                container.mux(stream.encode(av.VideoFrame.from_ndarray(np.ascontiguousarray(frame), format="rgb24")))
            container.mux(stream.encode())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
