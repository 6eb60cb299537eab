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

    vision (rung 1): rung 0's layout with the poses estimated from frozen pretrained image
        features (ladder.vision) by the localizer head (model.object_poses.localizer), told
        the task. No true poses at test time, no language model.

    full (rung 2): the whole IntentionVLA policy on a backbone preset (ladder.full): its
        condition is what the VLM makes of the image, the instruction and its reasoning.
"""
from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from intentionvla.model.object_poses import (ENV_STATE_KEY, ENV_STATE_NAMES, POSE_CONDITION_NAMES, STATE_NAMES,
                                             check_env_state_names, pose_condition)

__all__ = ["RUNGS", "ENV_STATE_KEY", "ENV_STATE_NAMES", "STATE_NAMES", "check_env_state_names", "check_rungs",
           "privileged_names", "task_onehot", "privileged_condition"]

RUNGS = ("privileged", "vision", "full")


def check_rungs(rungs: str | Sequence[str]) -> list[str]:
    """'privileged' or a list -> validated rung names (unknown names raise)."""
    names = [r.strip() for r in (rungs.split(",") if isinstance(rungs, str) else rungs) if r.strip()]
    unknown = [r for r in names if r not in RUNGS]
    if not names or unknown:
        raise ValueError(f"unknown rung(s) {unknown or names}; this ladder has {', '.join(RUNGS)}")
    return list(dict.fromkeys(names))


def privileged_names(tasks: Sequence[str]) -> list[str]:
    """Names of the privileged condition's dimensions."""
    return [*POSE_CONDITION_NAMES, *(f"task.{t}" for t in tasks)]


def task_onehot(task: str | Sequence[str], tasks: Sequence[str]) -> np.ndarray:
    """A task id -> (T,) one-hot, a list of ids -> (N, T); unknown ids raise."""
    ids = [task] if isinstance(task, str) else list(task)
    unknown = sorted(set(ids) - set(tasks))
    if unknown:
        raise ValueError(f"task(s) {unknown} are not among the rung's training tasks {list(tasks)}")
    onehot = np.eye(len(tasks), dtype=np.float32)[[list(tasks).index(t) for t in ids]]  # (N, T)
    return onehot[0] if isinstance(task, str) else onehot


def privileged_condition(state: np.ndarray, env_state: np.ndarray, task: str | Sequence[str],
                         tasks: Sequence[str]) -> np.ndarray:
    """state (..., 7), env_state (..., 10), task id(s) -> (..., F) float32 raw condition:
    the pose condition (model.object_poses) + the task one-hot."""
    return np.concatenate([pose_condition(state, env_state), task_onehot(task, tasks)], axis=-1).astype(np.float32)
