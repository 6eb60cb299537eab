"""Pinhole calibration of MuJoCo cameras in the OpenCV convention, and projection.

calib = {"camera", "width", "height", "K" (3x3), "R" (3x3), "t" (3,)} with
x_cam = R @ x_world + t and pixel = K @ x_cam / z (u right, v down)."""
from __future__ import annotations

import mujoco
import numpy as np

_FLIP = np.diag([1.0, -1.0, -1.0])  # MuJoCo camera (x right, y up, -z forward) -> OpenCV


def camera_calibration(model: mujoco.MjModel, data: mujoco.MjData, camera: str,
                       width: int, height: int) -> dict:
    """Calibration of `camera` at the current state (call after mj_forward/mj_step)."""
    cam = model.camera(camera).id
    fy = 0.5 * height / np.tan(np.deg2rad(model.cam_fovy[cam]) / 2)
    K = np.array([[fy, 0.0, width / 2], [0.0, fy, height / 2], [0.0, 0.0, 1.0]])
    R = (data.cam_xmat[cam].reshape(3, 3) @ _FLIP).T
    t = -R @ data.cam_xpos[cam]
    return {"camera": camera, "width": int(width), "height": int(height),
            "K": K.tolist(), "R": R.tolist(), "t": t.tolist()}


def project_points(calib: dict, pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World points (N, 3) -> pixels (N, 2) float64 and in_view (N,) bool (in front of
    the camera and inside the image)."""
    pts = np.asarray(pts, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise ValueError(f"points must have shape (N, 3), got {pts.shape}")
    K, R, t = (np.asarray(calib[k], dtype=np.float64) for k in ("K", "R", "t"))
    cam = pts @ R.T + t  # (N, 3)
    z = cam[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        uv = (cam @ K.T)[:, :2] / z[:, None]
    in_view = (z > 1e-6) & (uv[:, 0] >= 0) & (uv[:, 0] < calib["width"]) & (uv[:, 1] >= 0) & (uv[:, 1] < calib["height"])
    return uv, in_view
