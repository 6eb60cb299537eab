"""Spatial annotation modules: end-effector projection and object boxes (where things are in
the image; "grounding" in this project means the pose head's grounding scenes, sim.tasks).

End effector: the 3D position from ``observation.state`` projected through the episode's
camera calibration (OpenCV pinhole, see docs/architecture.md). Frames where it is behind
the camera or outside the image are marked out of view and get NaN coordinates.

Objects: a :class:`Detector` returns one box per frame (pixel xyxy, NaN = missing);
:func:`repair_boxes` replaces invalid ones (missing, out of bounds, implausible jumps) by
interpolation from the nearest valid frames and reports which were replaced.
"""
from __future__ import annotations

import json
import threading
from pathlib import Path
from typing import Protocol, Sequence

import numpy as np

from intentionvla.core.projection import check_calibration, project_points


def parse_calibration(meta_calibration: str | dict, camera: str) -> dict:
    """The calibration dict of ``camera`` from episode metadata (JSON string or dict)."""
    calibs = json.loads(meta_calibration) if isinstance(meta_calibration, str) else meta_calibration
    if not isinstance(calibs, dict) or camera not in calibs:
        have = sorted(calibs) if isinstance(calibs, dict) else type(calibs).__name__
        raise ValueError(f"episode calibration has no camera {camera!r} (has {have})")
    calib = calibs[camera]
    return check_calibration(calib)


def project_end_effector(position: np.ndarray, calib: dict) -> tuple[np.ndarray, np.ndarray]:
    """position (T, 3) world -> ee_uv (T, 2) float32 (NaN where out of view), in_view (T,)."""
    uv, in_view = project_points(calib, position)
    uv = np.where(in_view[:, None], uv, np.nan).astype(np.float32)
    return uv, in_view


# ----------------------------------------------------------------------------- detectors


class Detector(Protocol):
    """Finds one object per frame. ``name`` goes into provenance."""

    name: str

    def detect(self, episode: "EpisodeView", phrase: str, object_name: str) -> np.ndarray:
        """(T, 4) float32 pixel xyxy boxes, NaN where not found."""


class EpisodeView(Protocol):
    """What detectors read from an episode (see pipeline.EpisodeData)."""

    def frames(self) -> dict[str, np.ndarray]: ...

    def meta(self) -> dict: ...

    def video(self) -> np.ndarray: ...


class SimDetector:
    """Ground-truth boxes recorded by the simulator (``observation.gt_boxes``, rows in the
    order of the episode's ``object_names``)."""

    name = "sim"

    def detect(self, episode: EpisodeView, phrase: str, object_name: str) -> np.ndarray:
        frames, meta = episode.frames(), episode.meta()
        if "observation.gt_boxes" not in frames:
            raise ValueError("dataset has no observation.gt_boxes: use --detector florence2")
        names = list(meta.get("object_names") or [])
        if object_name not in names:
            raise ValueError(f"object {object_name!r} not in episode object_names {names}")
        boxes = np.asarray(frames["observation.gt_boxes"], dtype=np.float32)  # (T, n, 4)
        return boxes[:, names.index(object_name)].copy()


class Florence2Detector:
    """Florence-2 ``<CAPTION_TO_PHRASE_GROUNDING>`` on every ``stride``-th frame (the
    frames in between count as missing and are interpolated). Loaded from a local
    directory (``save_pretrained`` layout of model + processor); nothing is downloaded."""

    name = "florence2"
    task = "<CAPTION_TO_PHRASE_GROUNDING>"

    def __init__(self, path: str | Path, device: str = "cpu", batch_size: int = 8,
                 stride: int = 1, max_new_tokens: int = 32):
        import torch
        from transformers import AutoProcessor, Florence2ForConditionalGeneration

        path = Path(path)
        if not (path / "config.json").is_file():
            raise FileNotFoundError(f"no Florence-2 checkpoint (config.json) in {path}")
        self.path = str(path)
        self.device, self.batch_size, self.stride = device, batch_size, max(1, stride)
        self.max_new_tokens = max_new_tokens
        self.processor = AutoProcessor.from_pretrained(path, local_files_only=True)
        self.model = Florence2ForConditionalGeneration.from_pretrained(
            path, local_files_only=True, use_safetensors=True).to(device).eval()
        self._torch = torch
        self._lock = threading.Lock()  # one generate at a time: the pipeline is threaded

    def detect_images(self, images: Sequence[np.ndarray], phrase: str) -> np.ndarray:
        """images: list of (H, W, 3) uint8 -> (N, 4) boxes (the first grounded box)."""
        out = np.full((len(images), 4), np.nan, dtype=np.float32)
        for start in range(0, len(images), self.batch_size):
            batch = list(images[start:start + self.batch_size])
            inputs = self.processor(text=[self.task + phrase] * len(batch), images=batch,
                                    return_tensors="pt").to(self.device)
            with self._lock, self._torch.inference_mode():
                ids = self.model.generate(**inputs, max_new_tokens=self.max_new_tokens,
                                          do_sample=False, num_beams=1)
            texts = self.processor.batch_decode(ids, skip_special_tokens=False)
            for j, (text, image) in enumerate(zip(texts, batch)):
                parsed = self.processor.post_process_generation(
                    text, task=self.task, image_size=(image.shape[1], image.shape[0]))
                bboxes = parsed[self.task]["bboxes"]
                if bboxes:
                    out[start + j] = np.asarray(bboxes[0], dtype=np.float32)
        return out

    def detect(self, episode: EpisodeView, phrase: str, object_name: str) -> np.ndarray:
        video = episode.video()  # (T, H, W, 3)
        boxes = np.full((len(video), 4), np.nan, dtype=np.float32)
        picked = np.arange(0, len(video), self.stride)
        boxes[picked] = self.detect_images([video[i] for i in picked], phrase)
        return boxes


def make_detector(name: str, path: str | None = None, **kwargs) -> Detector:
    if name == "sim":
        return SimDetector()
    if name == "florence2":
        if not path:
            raise ValueError("--detector florence2 needs --detector-path (a local model dir)")
        return Florence2Detector(path, **kwargs)
    raise ValueError(f"unknown detector {name!r} (choose sim or florence2)")


# ----------------------------------------------------------------------------- repair


def valid_boxes(boxes: np.ndarray, width: int, height: int, max_jump: float = 0.25,
                tolerance: float = 2.0, window: int = 2) -> np.ndarray:
    """(T, 4) boxes -> (T,) bool: finite, non-degenerate, inside the image (within
    ``tolerance`` px), and whose centre lies within ``max_jump`` x image diagonal of the
    median centre of the valid boxes within ``window`` frames (spike rejection)."""
    boxes = np.asarray(boxes, dtype=np.float64)
    ok = np.isfinite(boxes).all(axis=1)
    with np.errstate(invalid="ignore"):
        ok &= (boxes[:, 2] > boxes[:, 0]) & (boxes[:, 3] > boxes[:, 1])
        ok &= (boxes[:, 0] >= -tolerance) & (boxes[:, 1] >= -tolerance)
        ok &= (boxes[:, 2] <= width + tolerance) & (boxes[:, 3] <= height + tolerance)
    centres = 0.5 * (boxes[:, :2] + boxes[:, 2:])
    limit = max_jump * float(np.hypot(width, height))
    first_pass = ok.copy()
    for t in np.flatnonzero(first_pass):
        lo, hi = max(0, t - window), min(len(boxes), t + window + 1)
        near = centres[lo:hi][first_pass[lo:hi]]
        if len(near) >= 3 and np.linalg.norm(centres[t] - np.median(near, axis=0)) > limit:
            ok[t] = False
    return ok


def repair_boxes(boxes: np.ndarray, width: int, height: int, **kwargs) -> tuple[np.ndarray, np.ndarray]:
    """Replace invalid boxes by linear interpolation between the nearest valid frames
    (constant beyond the first/last valid one). Returns (boxes (T, 4) float32,
    interpolated (T,) bool). With no valid frame at all the boxes stay NaN and nothing
    counts as interpolated."""
    boxes = np.asarray(boxes, dtype=np.float64)
    ok = valid_boxes(boxes, width, height, **kwargs)
    if not ok.any():
        return np.full(boxes.shape, np.nan, dtype=np.float32), np.zeros(len(boxes), dtype=bool)
    t, good = np.arange(len(boxes)), np.flatnonzero(ok)
    fixed = np.stack([np.interp(t, good, boxes[good, c]) for c in range(4)], axis=1)
    return fixed.astype(np.float32), ~ok
