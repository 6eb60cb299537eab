"""What each rung of the diagnostic ladder conditions the action expert on.

A rung differs from the real policy only in its condition: the same connector + DiT,
normalization, chunk execution and evaluation harness read it.

    privileged (rung 0): true object poses + end-effector state + task one-hot, no vision,
        no language. Per frame, a vector laid out as `privileged_names(tasks)`:
        observation.environment_state (the task's target and placement poses,
        sim.env.ENVIRONMENT_STATE_NAMES), observation.state (7,), the target and
        placement positions relative to the gripper (3 + 3), the turn that aligns the
        gripper with the target and the one that aligns the target with the placement
        (mod pi, 1 + 1), and the task one-hot.

    vision (rung 1): frozen pretrained image features (ladder.vision) + what a real robot
        knows without a model of the scene: its end-effector state (7,) and the task one-hot,
        laid out as `vision_names(tasks)`; or, with the localizer head (ladder.localizer),
        rung 0's layout with the poses estimated from the image. No true poses at test
        time, no language model.

    full (rung 2): the whole IntentionVLA policy on a backbone preset (ladder.full): its
        condition is what the VLM makes of the image, the instruction and its reasoning.
"""
from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from intentionvla.sim.env import ENVIRONMENT_STATE_NAMES

RUNGS = ("privileged", "vision", "full")
ENV_STATE_KEY = "observation.environment_state"
STATE_NAMES = ("x", "y", "z", "roll", "pitch", "yaw", "gripper")
# The environment-state layout rung 0 expects (the simulator's; a user's dataset must match).
ENV_STATE_NAMES = tuple(ENVIRONMENT_STATE_NAMES)
TARGET_XYZ, PLACEMENT_XYZ = slice(0, 3), slice(5, 8)
_TARGET_2YAW, _PLACEMENT_2YAW = slice(3, 5), slice(8, 10)  # (cos 2yaw, sin 2yaw)


def check_rungs(rungs: str | Sequence[str]) -> list[str]:
    """'privileged' or a list -> validated rung names (unknown names raise)."""
    names = [r.strip() for r in (rungs.split(",") if isinstance(rungs, str) else rungs) if r.strip()]
    unknown = [r for r in names if r not in RUNGS]
    if not names or unknown:
        raise ValueError(f"unknown rung(s) {unknown or names}; this ladder has {', '.join(RUNGS)}")
    return list(dict.fromkeys(names))


def privileged_names(tasks: Sequence[str]) -> list[str]:
    """Names of the privileged condition's dimensions."""
    return [*(f"env.{n}" for n in ENV_STATE_NAMES), *(f"state.{n}" for n in STATE_NAMES),
            *(f"target_rel.{a}" for a in "xyz"), *(f"placement_rel.{a}" for a in "xyz"),
            "target_rel.yaw", "placement_to_target.yaw", *(f"task.{t}" for t in tasks)]


def vision_names(tasks: Sequence[str]) -> list[str]:
    """Names of the vision rung's vector condition (its image tokens come beside it)."""
    return [*(f"state.{n}" for n in STATE_NAMES), *(f"task.{t}" for t in tasks)]


def task_onehot(task: str | Sequence[str], tasks: Sequence[str]) -> np.ndarray:
    """A task id -> (T,) one-hot, a list of ids -> (N, T); unknown ids raise."""
    ids = [task] if isinstance(task, str) else list(task)
    unknown = sorted(set(ids) - set(tasks))
    if unknown:
        raise ValueError(f"task(s) {unknown} are not among the rung's training tasks {list(tasks)}")
    onehot = np.eye(len(tasks), dtype=np.float32)[[list(tasks).index(t) for t in ids]]  # (N, T)
    return onehot[0] if isinstance(task, str) else onehot


def _check_state(state: np.ndarray) -> np.ndarray:
    state = np.asarray(state, dtype=np.float32)
    if state.shape[-1] != len(STATE_NAMES):
        raise ValueError(f"the rung's condition needs the end-effector state (..., {len(STATE_NAMES)}), "
                         f"got {state.shape}")
    return state


def vision_condition(state: np.ndarray, task: str | Sequence[str], tasks: Sequence[str]) -> np.ndarray:
    """state (..., 7), task id(s) -> (..., 7 + T) float32 raw vector condition of rung 1."""
    return np.concatenate([_check_state(state), task_onehot(task, tasks)], axis=-1).astype(np.float32)


def object_positions(env_state: np.ndarray) -> np.ndarray:
    """Environment state (..., 10) -> the target's and the placement's x, y, z: (..., 2, 3)."""
    env_state = np.asarray(env_state)
    return np.stack([env_state[..., TARGET_XYZ], env_state[..., PLACEMENT_XYZ]], axis=-2)


def _half_turn(double_angle: np.ndarray) -> np.ndarray:
    """A difference of doubled yaws (rad) -> the turn it asks for, in [-pi/2, pi/2]
    (a two-finger grasp and these objects' footprints are symmetric under a half turn)."""
    return np.arctan2(np.sin(double_angle), np.cos(double_angle)) / 2


def privileged_condition(state: np.ndarray, env_state: np.ndarray, task: str | Sequence[str],
                         tasks: Sequence[str]) -> np.ndarray:
    """state (..., 7), env_state (..., 10), task id(s) -> (..., F) float32 raw condition."""
    state = _check_state(state)
    env_state = np.asarray(env_state, dtype=np.float32)
    if env_state.shape[-1] != len(ENV_STATE_NAMES):
        raise ValueError(f"privileged condition needs the environment state (..., {len(ENV_STATE_NAMES)}), "
                         f"got {env_state.shape}")
    onehot = task_onehot(task, tasks)
    rel_target = env_state[..., TARGET_XYZ] - state[..., :3]
    rel_place = env_state[..., PLACEMENT_XYZ] - state[..., :3]
    target_2yaw = np.arctan2(env_state[..., 4], env_state[..., 3])
    placement_2yaw = np.arctan2(env_state[..., 9], env_state[..., 8])
    turns = np.stack([_half_turn(target_2yaw - 2 * state[..., 5]),  # gripper -> target
                      _half_turn(placement_2yaw - target_2yaw)], axis=-1)  # held target -> placement
    return np.concatenate([env_state, state, rel_target, rel_place, turns, onehot], axis=-1).astype(np.float32)


def check_env_state_names(names: Sequence[str] | None, where: str) -> None:
    """A dataset's environment-state names must be rung 0's layout."""
    if names is None or tuple(names) != ENV_STATE_NAMES:
        raise ValueError(f"{where}: {ENV_STATE_KEY} must list {list(ENV_STATE_NAMES)} (the target and placement "
                         f"poses), got {names}; record the dataset with `intentionvla sim record` (sim version 2)")
