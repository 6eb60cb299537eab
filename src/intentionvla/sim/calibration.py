"""Pinhole calibration of MuJoCo cameras in the OpenCV convention (projection with it:
`intentionvla.core.projection.project_points`).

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
