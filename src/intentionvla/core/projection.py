"""Pinhole projection in the OpenCV convention (no MuJoCo: the simulator, the annotator
and the object-pose head read the same calibration this way).

calib = {"camera", "width", "height", "K" (3x3), "R" (3x3), "t" (3,)} with
x_cam = R @ x_world + t and pixel = K @ x_cam / z (u right, v down).
"""
from __future__ import annotations

import numpy as np

CALIBRATION_KEYS = ("width", "height", "K", "R", "t")


def check_calibration(calib: dict) -> dict:
    """Return `calib`, or raise ValueError naming the fields it lacks."""
    missing = [k for k in CALIBRATION_KEYS if k not in calib]
    if missing:
        raise ValueError(f"camera calibration lacks {missing} (needs {', '.join(CALIBRATION_KEYS)})")
    return calib


def project_points(calib: dict, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World points (N, 3) -> pixels (N, 2) float64 and in_view (N,) bool (in front of
    the camera and inside the image)."""
    check_calibration(calib)
    points = np.asarray(points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3:
        raise ValueError(f"points must have shape (N, 3), got {points.shape}")
    K, R, t = (np.asarray(calib[k], dtype=np.float64) for k in ("K", "R", "t"))
    cam = points @ R.T + t  # (N, 3)
    z = cam[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        uv = (cam @ K.T)[:, :2] / z[:, None]
    in_view = (z > 1e-6) & (uv[:, 0] >= 0) & (uv[:, 0] < calib["width"]) & (uv[:, 1] >= 0) & (uv[:, 1] < calib["height"])
    return uv, in_view
