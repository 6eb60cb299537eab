"""The last gate before an action chunk leaves the server.

Actions follow docs/architecture.md: `[dx, dy, dz, droll, dpitch, dyaw, gripper]` per
control step. The filter refuses non-finite chunks outright (a NaN must never become a
command, and clamping a NaN silently yields a NaN or an arbitrary bound), clamps each
step's position and rotation deltas, integrates the position over the chunk from the
current state and keeps every intermediate target inside the workspace box, and clamps
the gripper target to [0, 1]. `gate` applies it to a policy's `ActionChunk`: the gated
chunk's targets (a relative policy's) are where the gated deltas lead.
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from intentionvla.core.action_chunk import ActionChunk
from intentionvla.core.schema import ACTION_DIM


class UnsafeActionError(RuntimeError):
    """The policy produced an action chunk that cannot be made safe (NaN/Inf, bad shape)."""


@dataclass(frozen=True)
class SafetyLimits:
    """Per-step delta limits and the workspace box (world frame, metres / radians).

    The defaults match the simulator's WidowX-250s (3 cm and 0.25 rad per step, a box
    around its table scene, base at the origin, table top at z = 0); set the real cell's
    box with `serve --workspace`.
    """

    max_delta_pos: float = 0.03  # m per control step, per axis
    max_delta_rot: float = 0.25  # rad per control step, per axis
    workspace_low: tuple[float, float, float] = (-0.1, -0.6, -0.02)
    workspace_high: tuple[float, float, float] = (0.65, 0.6, 0.6)
    gripper_low: float = 0.0
    gripper_high: float = 1.0

    def __post_init__(self) -> None:
        # NaN compares False with everything, so test for the good case: a NaN limit would
        # clip every action to NaN, an infinite one would silently remove the bound.
        for name in ("max_delta_pos", "max_delta_rot"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"safety limit {name} must be a finite positive number, got {value}")
        box = np.asarray([*self.workspace_low, *self.workspace_high, self.gripper_low, self.gripper_high],
                         dtype=np.float64)
        if box.shape != (8,) or not np.isfinite(box).all():
            raise ValueError(f"the workspace box and gripper range must be finite numbers (3 + 3 + 2), got "
                             f"low {self.workspace_low}, high {self.workspace_high}, "
                             f"gripper [{self.gripper_low}, {self.gripper_high}]")
        if not all(lo < hi for lo, hi in zip(self.workspace_low, self.workspace_high)):
            raise ValueError(f"workspace box low {self.workspace_low} must be below high {self.workspace_high}")
        if not self.gripper_low < self.gripper_high:
            raise ValueError(f"gripper range [{self.gripper_low}, {self.gripper_high}] must be increasing")

    def to_json(self) -> dict:
        return {
            "max_delta_pos": self.max_delta_pos, "max_delta_rot": self.max_delta_rot,
            "workspace_low": list(self.workspace_low), "workspace_high": list(self.workspace_high),
            "gripper": [self.gripper_low, self.gripper_high],
        }


@dataclass(frozen=True)
class SafetyReport:
    clamped_values: int  # how many entries of the chunk were changed
    workspace_checked: bool  # False when no state was given (deltas/gripper still clamped)

    def to_json(self) -> dict:
        return {"clamped_values": self.clamped_values, "workspace_checked": self.workspace_checked}


def gated_targets(safe_actions: np.ndarray, state: np.ndarray) -> np.ndarray:
    """The world-frame position targets (H, 3) a gated chunk (`make_safe`'s output) reaches
    from `state` (7,): the waypoints a client that feeds back its measured position tracks,
    so they obey the same per-step limits and workspace box as the deltas."""
    position = np.asarray(state, dtype=np.float64)[:3]
    return (position + np.cumsum(np.asarray(safe_actions, dtype=np.float64)[:, :3], axis=0)).astype(np.float32)


def make_safe(actions: np.ndarray, state: np.ndarray | None,
              limits: SafetyLimits) -> tuple[np.ndarray, SafetyReport]:
    """Return a clamped copy of `actions` (H, 7) and what was changed.

    `state` (7,) is the current end-effector state; without it the workspace box cannot
    be enforced, which the report says.
    """
    actions = np.asarray(actions)
    if actions.ndim != 2 or actions.shape[1] != ACTION_DIM or actions.shape[0] == 0:
        raise UnsafeActionError(f"policy returned actions of shape {actions.shape}; expected (H, {ACTION_DIM})")
    if actions.dtype.kind not in "iuf" or not np.isfinite(actions).all():
        raise UnsafeActionError("policy produced a non-finite action (NaN or Inf); no command was sent")
    safe = actions.astype(np.float32, copy=True)  # (H, 7)
    safe[:, 0:3] = np.clip(safe[:, 0:3], -limits.max_delta_pos, limits.max_delta_pos)
    safe[:, 3:6] = np.clip(safe[:, 3:6], -limits.max_delta_rot, limits.max_delta_rot)
    safe[:, 6] = np.clip(safe[:, 6], limits.gripper_low, limits.gripper_high)
    if state is not None:
        low = np.asarray(limits.workspace_low, dtype=np.float64)
        high = np.asarray(limits.workspace_high, dtype=np.float64)
        position = np.asarray(state, dtype=np.float64)[:3]  # (3,)
        for step in safe:  # integrate the chunk: every intermediate target stays inside
            # A robot already outside the box may move back in, never further out.
            target = np.clip(position + step[:3], np.minimum(low, position), np.maximum(high, position))
            step[:3] = (target - position).astype(np.float32)
            position = position + step[:3].astype(np.float64)
    if not np.isfinite(safe).all():  # the last word: whatever happened above, no NaN leaves
        raise UnsafeActionError("the safety filter produced a non-finite action; no command was sent")
    changed = int(np.count_nonzero(safe != actions.astype(np.float32)))
    return safe, SafetyReport(clamped_values=changed, workspace_checked=state is not None)


def gate(chunk: ActionChunk, state: np.ndarray | None, limits: SafetyLimits) -> tuple[ActionChunk, SafetyReport]:
    """The chunk as it may leave the server, and what was changed: its actions clamped
    (`make_safe`), its targets (a chunk with targets needs `state` (7,)) replaced by where
    the clamped deltas lead from `state` (`gated_targets`); the normalized chunk is kept."""
    if chunk.targets is not None and state is None:
        raise ValueError("a chunk with position targets is gated from the robot's state: pass it")
    safe, report = make_safe(chunk.actions, state, limits)
    targets = None if chunk.targets is None else gated_targets(safe, state)
    return replace(chunk, actions=safe, targets=targets), report
