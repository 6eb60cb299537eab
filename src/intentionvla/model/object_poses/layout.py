"""The objects' poses as an action expert reads them: one home for their layout.

A recorded frame's `observation.environment_state` holds the true poses of the task's two
objects (`ENV_STATE_NAMES`: target then placement, x y z and the doubled yaw's cos / sin;
the yaw is doubled because a two-finger grasp and these footprints are symmetric under a
half turn). The pose condition adds what a controller needs from them:

    pose_condition(state (..., 7), env_state (..., 10)) -> (..., 25) float32, laid out as
        POSE_CONDITION_NAMES: env_state, state, the target's and the placement's position
        relative to the gripper (3 + 3), the turn that aligns the gripper with the target
        and the one that aligns the target with the placement (mod pi, 1 + 1)

Rung 0 of the ladder reads it with the true poses (+ the task one-hot), rung 1 and the
policy's `object_poses` option with poses estimated from the image (model.object_poses.localizer).

    image_positions(env_state, calibration) -> (..., 2, 2) the objects' image positions in [-1, 1]
    fixed_calibration(episode metas, camera, where) -> the one camera calibration of a dataset
"""
from __future__ import annotations

from collections.abc import Iterable, Sequence

import numpy as np

from intentionvla.core.projection import project_points

ENV_STATE_KEY = "observation.environment_state"
ENV_STATE_NAMES = tuple(f"{obj}_{field}" for obj in ("target", "placement")
                        for field in ("x", "y", "z", "cos2yaw", "sin2yaw"))
STATE_NAMES = ("x", "y", "z", "roll", "pitch", "yaw", "gripper")
TARGET_XYZ, PLACEMENT_XYZ = slice(0, 3), slice(5, 8)
POSE_CONDITION_NAMES = (*(f"env.{n}" for n in ENV_STATE_NAMES), *(f"state.{n}" for n in STATE_NAMES),
                        *(f"target_rel.{a}" for a in "xyz"), *(f"placement_rel.{a}" for a in "xyz"),
                        "target_rel.yaw", "placement_to_target.yaw")


def _checked(values: np.ndarray, names: Sequence[str], what: str) -> np.ndarray:
    values = np.asarray(values, dtype=np.float32)
    if values.shape[-1] != len(names):
        raise ValueError(f"the pose condition needs the {what} (..., {len(names)}) {list(names)}, got {values.shape}")
    return values


def check_state(state: np.ndarray) -> np.ndarray:
    """The end-effector state (..., 7) as float32 (a clear error for another width)."""
    return _checked(state, STATE_NAMES, "end-effector state")


def check_env_state(env_state: np.ndarray) -> np.ndarray:
    """The objects' poses (..., 10) as float32 (a clear error for another width)."""
    return _checked(env_state, ENV_STATE_NAMES, "environment state")


def check_env_state_names(names: Sequence[str] | None, where: str) -> None:
    """A dataset's environment-state names must be this layout."""
    if names is None or tuple(names) != ENV_STATE_NAMES:
        raise ValueError(f"{where}: {ENV_STATE_KEY} must list {list(ENV_STATE_NAMES)} (the target and placement "
                         f"poses), got {names}; record the dataset with `intentionvla sim record` (sim version 2)")


def object_positions(env_state: np.ndarray) -> np.ndarray:
    """Environment state (..., 10) -> the target's and the placement's x, y, z: (..., 2, 3)."""
    env_state = np.asarray(env_state)
    return np.stack([env_state[..., TARGET_XYZ], env_state[..., PLACEMENT_XYZ]], axis=-2)


def _half_turn(double_angle: np.ndarray) -> np.ndarray:
    """A difference of doubled yaws (rad) -> the turn it asks for, in [-pi/2, pi/2]."""
    return np.arctan2(np.sin(double_angle), np.cos(double_angle)) / 2


def pose_condition(state: np.ndarray, env_state: np.ndarray) -> np.ndarray:
    """state (..., 7), env_state (..., 10) -> (..., 25) float32, laid out as POSE_CONDITION_NAMES."""
    state, env_state = check_state(state), check_env_state(env_state)
    rel_target = env_state[..., TARGET_XYZ] - state[..., :3]
    rel_place = env_state[..., PLACEMENT_XYZ] - state[..., :3]
    target_2yaw = np.arctan2(env_state[..., 4], env_state[..., 3])
    placement_2yaw = np.arctan2(env_state[..., 9], env_state[..., 8])
    turns = np.stack([_half_turn(target_2yaw - 2 * state[..., 5]),  # gripper -> target
                      _half_turn(placement_2yaw - target_2yaw)], axis=-1)  # held target -> placement
    return np.concatenate([env_state, state, rel_target, rel_place, turns], axis=-1).astype(np.float32)


def image_positions(env_state: np.ndarray, calibration: dict) -> np.ndarray:
    """Environment state (S, 10) -> the target's and the placement's image positions (S, 2, 2)
    in [-1, 1] (u right, v down): the localizer's labels."""
    points = object_positions(env_state)  # (S, 2, 3)
    uv, _ = project_points(calibration, points.reshape(-1, 3))
    size = np.array([calibration["width"], calibration["height"]], dtype=np.float64)
    return (uv / size * 2 - 1).reshape(*points.shape[:-1], 2).astype(np.float32)


def fixed_calibration(metas: Iterable[dict], camera: str, where: str) -> dict:
    """The camera calibration every episode meta stores for `camera` (sim record writes it):
    one fixed camera, or a clear error (none stored, or the camera moves between episodes)."""
    calibration = None
    for meta in metas:
        calib = (meta.get("calibration") or {}).get(camera)
        if calib is None:
            raise ValueError(f"{where}: episode {meta.get('episode_index')} has no {camera!r} camera calibration; "
                             f"the object localizer's labels are the objects' image positions")
        calibration = calibration or calib
        if not all(np.allclose(calib[k], calibration[k], atol=1e-6) for k in ("K", "R", "t", "width", "height")):
            raise ValueError(f"{where}: the {camera!r} camera moves between episodes (episode "
                             f"{meta.get('episode_index')}); the object localizer reads one fixed camera")
    if calibration is None:
        raise ValueError(f"{where}: no episodes")
    return calibration
