"""MP4 encode/decode with PyAV: one camera's episode as (T, H, W, 3) uint8 RGB frames
(datasets), and rollout videos of any size (`write_mp4`, `read_mp4`).

Frames are stamped pts = i / fps exactly, which is what LeRobot's decoders check the
parquet `timestamp` column against (tolerance 1e-4 s).
"""
from __future__ import annotations

import os
from fractions import Fraction
from pathlib import Path

import av
import numpy as np

from intentionvla.core.atomic import atomic_path

CODEC = "libx264"  # h264: decodes with PyAV, torchcodec and browsers; LeRobot accepts it
PIX_FMT = "yuv420p"
CRF = 18  # visually lossless at 224 px; keeps fine detail for detectors and policies


def encode_video(path: str | os.PathLike, frames: np.ndarray, fps: int, crf: int = CRF) -> None:
    """Atomically write `frames` (T, H, W, 3) uint8 RGB as an h264 MP4 at `fps`."""
    if frames.ndim != 4 or frames.shape[-1] != 3 or frames.dtype != np.uint8:
        raise ValueError(f"video frames must be (T, H, W, 3) uint8, got {frames.shape} {frames.dtype}")
    t, h, w, _ = frames.shape
    if t == 0:
        raise ValueError("cannot encode a video with no frames")
    if h % 2 or w % 2:
        raise ValueError(f"h264/yuv420p needs even image sides, got {h}x{w}")
    with atomic_path(path) as tmp, av.open(str(tmp), mode="w", format="mp4") as container:
        stream = container.add_stream(
            CODEC, rate=fps, options={"crf": str(crf), "preset": "fast", "g": str(fps)}
        )
        stream.width, stream.height, stream.pix_fmt = w, h, PIX_FMT
        stream.codec_context.time_base = Fraction(1, fps)
        for i, image in enumerate(frames):
            frame = av.VideoFrame.from_ndarray(np.ascontiguousarray(image), format="rgb24")
            frame.pts = i
            frame.time_base = Fraction(1, fps)
            container.mux(stream.encode(frame))
        container.mux(stream.encode(None))


def decode_video(
    path: str | os.PathLike,
    start_s: float = 0.0,
    end_s: float | None = None,
    tolerance_s: float = 1e-4,
) -> tuple[np.ndarray, np.ndarray]:
    """Decode frames with timestamp in [start_s, end_s) -> (frames (T,H,W,3) uint8, pts_s (T,))."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"video file missing: {path}")
    frames, stamps = [], []
    try:
        with av.open(str(path)) as container:
            stream = container.streams.video[0]
            stream.thread_type = "AUTO"
            if start_s > tolerance_s:
                container.seek(int(start_s / stream.time_base), stream=stream, backward=True)
            for frame in container.decode(stream):
                ts = float(frame.pts * frame.time_base)
                if ts < start_s - tolerance_s:
                    continue
                if end_s is not None and ts >= end_s - tolerance_s:
                    break
                frames.append(frame.to_ndarray(format="rgb24"))
                stamps.append(ts)
    except (av.error.InvalidDataError, av.error.EOFError, IndexError) as exc:
        raise ValueError(f"corrupt or unreadable video file {path}: {exc}") from exc
    if not frames:
        raise ValueError(f"no video frames in [{start_s}, {end_s}) s in {path}")
    return np.stack(frames), np.asarray(stamps)


def video_info(path: str | os.PathLike) -> dict:
    """LeRobot's per-feature `info` block for a video file (info.json features[key].info)."""
    with av.open(str(path)) as container:
        stream = container.streams.video[0]
        return {
            "video.height": stream.height,
            "video.width": stream.width,
            "video.codec": stream.codec_context.codec.canonical_name,
            "video.pix_fmt": stream.pix_fmt,
            "video.is_depth_map": False,
            "video.fps": int(stream.base_rate),
            "video.channels": 3,
            "has_audio": False,
        }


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
