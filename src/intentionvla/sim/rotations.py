"""Small rotation helpers (numpy). Euler angles are extrinsic XYZ (roll, pitch, yaw):
R = Rz(yaw) @ Ry(pitch) @ Rx(roll), the convention of the state and action vectors."""
from __future__ import annotations

import numpy as np


def euler_to_mat(rpy: np.ndarray) -> np.ndarray:
    """(3,) extrinsic XYZ Euler -> (3, 3) rotation matrix."""
    r, p, y = rpy
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    return np.array([
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ])


def mat_to_euler(mat: np.ndarray) -> np.ndarray:
    """(3, 3) rotation matrix -> (3,) extrinsic XYZ Euler (roll, pitch, yaw)."""
    pitch = np.arcsin(np.clip(-mat[2, 0], -1.0, 1.0))
    roll = np.arctan2(mat[2, 1], mat[2, 2])
    yaw = np.arctan2(mat[1, 0], mat[0, 0])
    return np.array([roll, pitch, yaw])


def euler_to_quat(rpy: np.ndarray) -> np.ndarray:
    """(3,) extrinsic XYZ Euler -> (4,) quaternion (w, x, y, z)."""
    return mat_to_quat(euler_to_mat(rpy))


def mat_to_quat(mat: np.ndarray) -> np.ndarray:
    """(3, 3) -> (4,) unit quaternion (w, x, y, z) with w >= 0."""
    import mujoco

    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, np.ascontiguousarray(mat, dtype=np.float64).ravel())
    return quat if quat[0] >= 0 else -quat


def quat_to_mat(quat: np.ndarray) -> np.ndarray:
    """(4,) quaternion (w, x, y, z) -> (3, 3)."""
    import mujoco

    mat = np.zeros(9)
    mujoco.mju_quat2Mat(mat, np.asarray(quat, dtype=np.float64))
    return mat.reshape(3, 3)


def yaw_quat(yaw: float) -> np.ndarray:
    """Quaternion (w, x, y, z) of a rotation by `yaw` about world z."""
    return np.array([np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)])


def quat_yaw(quat: np.ndarray) -> float:
    """Heading (rotation about z) of a quaternion (w, x, y, z)."""
    w, x, y, z = quat
    return float(np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z)))


def wrap_angle(a: np.ndarray | float) -> np.ndarray | float:
    """Wrap angles to [-pi, pi)."""
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def rotation_error(target: np.ndarray, current: np.ndarray) -> np.ndarray:
    """(3,) world-frame axis-angle vector rotating `current` (3, 3) onto `target` (3, 3)."""
    import mujoco

    q_err = mat_to_quat(target @ current.T)
    vel = np.zeros(3)
    mujoco.mju_quat2Vel(vel, q_err, 1.0)
    return vel
