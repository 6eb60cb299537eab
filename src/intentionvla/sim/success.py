"""Task success in the spirit of SimplerEnv's evaluate(): the target rests on (inside)
the placement object, the gripper has let go of it, and it has stayed still for a few
consecutive control steps."""
from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from intentionvla.sim.objects import ObjectSpec


@dataclass(frozen=True)
class SuccessConfig:
    min_gap: float = -0.015  # target bottom minus placement top (m), "on"
    max_gap: float = 0.03
    xy_margin: float = 0.0  # extra slack on the footprint (m)
    max_lin_vel: float = 0.03  # m/s, mean over the last control step
    max_ang_vel: float = 0.5  # rad/s, mean over the last control step
    stable_steps: int = 3  # consecutive control steps


@dataclass
class SuccessState:
    placed: bool = False  # geometry: on / in the placement object
    released: bool = False  # no contact with the gripper
    grasped: bool = False  # held between both fingers
    stable: bool = False  # near-zero velocity
    streak: int = 0  # consecutive steps with all of the above
    success: bool = False


def _corners(half: np.ndarray, center: np.ndarray) -> np.ndarray:
    signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
    return signs * half + center  # (8, 3)


class SuccessChecker:
    """Tracks success of one episode; `update(data)` once per control step."""

    def __init__(self, model: mujoco.MjModel, target: ObjectSpec, placement: ObjectSpec,
                 relation: str, config: SuccessConfig = SuccessConfig()):
        if relation == "on" and placement.surface is None:
            raise ValueError(f"placement object '{placement.name}' has no surface for relation 'on'")
        if relation == "in" and placement.container is None:
            raise ValueError(f"placement object '{placement.name}' is not a container for relation 'in'")
        self.model, self.target, self.placement, self.relation, self.config = model, target, placement, relation, config
        self.target_body = model.body(target.body).id
        self.placement_body = model.body(placement.body).id
        self.target_geoms = np.flatnonzero(model.geom_bodyid == self.target_body)
        self.left_pad = model.geom("left_finger_pad").id
        self.right_pad = model.geom("right_finger_pad").id
        robot_bodies = [i for i in range(model.nbody) if model.body(i).name.startswith("wx250s/")]
        self.robot_geoms = np.flatnonzero(np.isin(model.geom_bodyid, robot_bodies))
        self._corners = _corners(target.box_half, target.box_center)
        self.reset()

    def reset(self) -> None:
        self.state = SuccessState()
        self._last_pose: tuple[np.ndarray, np.ndarray, float] | None = None  # (pos, quat, time)

    def placed(self, data: mujoco.MjData) -> bool:
        """Is the target on / in the placement object (pure geometry)?"""
        pos = data.xpos[self.target_body]
        rot = data.xmat[self.target_body].reshape(3, 3)
        corners = self._corners @ rot.T + pos  # (8, 3) world
        center, bottom = corners.mean(0), corners[:, 2].min()
        base = data.xpos[self.placement_body]
        base_rot = data.xmat[self.placement_body].reshape(3, 3)
        local = base_rot.T @ (center - base)
        m = self.config.xy_margin
        if self.relation == "on":
            surf = self.placement.surface
            inside = np.all(np.abs(local[:2] - np.asarray(surf["center"])) <= np.asarray(surf["half"]) + m)
            gap = bottom - (base[2] + surf["top"])
            return bool(inside and self.config.min_gap <= gap <= self.config.max_gap)
        box = self.placement.container
        inside = np.all(np.abs(local[:2]) <= np.asarray(box["half"]) + m)
        height = bottom - base[2]
        return bool(inside and box["floor"] - 0.01 <= height <= 0.6 * box["rim"])

    def contacts(self, data: mujoco.MjData) -> tuple[bool, bool, bool]:
        """(touches any robot geom, touches left pad, touches right pad) for the target."""
        if data.ncon == 0:
            return False, False, False
        pairs = data.contact.geom[: data.ncon]  # (ncon, 2)
        mine = np.isin(pairs, self.target_geoms)
        other = np.where(mine[:, 0], pairs[:, 1], pairs[:, 0])[mine.any(1)]
        return bool(np.isin(other, self.robot_geoms).any()), bool((other == self.left_pad).any()), bool((other == self.right_pad).any())

    def _moved_little(self, data: mujoco.MjData) -> bool:
        """Mean speed since the previous update under the limits (robust to contact jitter)."""
        pos, quat, now = data.xpos[self.target_body].copy(), data.xquat[self.target_body].copy(), data.time
        last, self._last_pose = self._last_pose, (pos, quat, now)
        if last is None or now <= last[2]:
            return False
        dt = now - last[2]
        dq = np.zeros(3)
        mujoco.mju_subQuat(dq, quat, last[1])
        return bool(np.linalg.norm(pos - last[0]) / dt <= self.config.max_lin_vel
                    and np.linalg.norm(dq) / dt <= self.config.max_ang_vel)

    def update(self, data: mujoco.MjData) -> SuccessState:
        touching, left, right = self.contacts(data)
        s = self.state
        s.stable = self._moved_little(data)
        s.placed = self.placed(data)
        s.released = not touching
        s.grasped = left and right
        s.streak = s.streak + 1 if (s.placed and s.released and s.stable) else 0
        s.success = s.streak >= self.config.stable_steps
        return s

