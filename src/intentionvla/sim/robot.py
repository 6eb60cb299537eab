"""WidowX-250s for MuJoCo, written from the Interbotix URDF data, and its end-effector
controller: damped least-squares IK on the `gripper` site for 7-DoF delta actions.

`robot_xml()` returns MJCF fragments (assets, body tree, actuators) that scene.py puts in
the room; `enable_gravity_compensation(spec)` must run on the MjSpec before compiling.
"""
from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from intentionvla.core.schema import CONTROL_FPS
from intentionvla.sim import assets, urdf
from intentionvla.sim.rotations import (
    euler_to_mat,
    mat_to_euler,
    mat_to_quat,
    rotation_error,
    wrap_angle,
)

PREFIX = "wx250s/"
ARM_JOINTS = ("waist", "shoulder", "elbow", "forearm_roll", "wrist_angle", "wrist_rotate")
FINGER_JOINTS = ("left_finger", "right_finger")
SITE = "gripper"
CONTROL_HZ = CONTROL_FPS
TIMESTEP = 0.002
SUBSTEPS = round(1.0 / (CONTROL_HZ * TIMESTEP))  # 50 physics steps per control step
MAX_DPOS = 0.03  # m per control step, per axis
MAX_DROT = 0.25  # rad per control step, per axis
HOME = np.array([0.0, -0.305, 0.447, 0.0, 1.428, 0.0])  # gripper down at (0.22, 0, 0.17)

# Position servos (kp, kv) per arm joint; the gripper is strong on purpose (kp 1000).
_ARM_GAINS = ((1000, 30), (1200, 40), (1000, 25), (150, 3), (200, 4), (100, 2))
_FINGER_GAINS = (1000, 12)
_FINGER_FORCE = 20.0
# Finger travel: the URDF allows 0.015-0.037 m per finger (5.2 cm max gap); we widen the
# upper limit so the gripper opens to 7.8 cm and can take a phone across its width.
FINGER_UPPER = 0.050
# Finger pad: inner face at the finger's slide coordinate (gap = 2 q) minus this inset.
FINGER_INSET = 0.011
# The `gripper` site frame: z up the approach axis, y along the fingers. With the gripper
# pointing straight down it equals the world frame (roll = pitch = 0): no gimbal lock.
_SITE_QUAT = (0.7071067811865476, 0.0, -0.7071067811865476, 0.0)


def _fmt(v) -> str:
    return " ".join(f"{float(x):.9g}" for x in np.ravel(v))


def _rpy_quat(rpy: np.ndarray) -> np.ndarray:
    return mat_to_quat(euler_to_mat(rpy))


def _inertial_xml(inertial: urdf.Inertial) -> str:
    rot = euler_to_mat(inertial.rpy)
    full = rot @ inertial.inertia @ rot.T  # inertia in the link frame
    fullinertia = [full[0, 0], full[1, 1], full[2, 2], full[0, 1], full[0, 2], full[1, 2]]
    return (f'<inertial pos="{_fmt(inertial.xyz)}" mass="{inertial.mass:.9g}" '
            f'fullinertia="{_fmt(fullinertia)}"/>')


def _link_xml(robot: urdf.Robot, name: str, joint: urdf.Joint | None, depth: int) -> str:
    link = robot.links[name]
    short = name.removeprefix(PREFIX)
    pad = "  " * depth
    attrs = f'name="{name}"'
    if joint is not None:
        attrs += f' pos="{_fmt(joint.xyz)}" quat="{_fmt(_rpy_quat(joint.rpy))}"'
    lines = [f"{pad}<body {attrs}>"]
    if link.visuals:  # links without meshes are URDF frames: no mass of their own here
        lines.append(pad + "  " + _inertial_xml(link.inertial))
    if joint is not None and joint.type in ("revolute", "prismatic"):
        kind = "hinge" if joint.type == "revolute" else "slide"
        lower, upper = joint.lower, joint.upper
        if joint.name in FINGER_JOINTS:
            lower, upper = (lower, FINGER_UPPER) if upper > 0 else (-FINGER_UPPER, upper)
        lines.append(f'{pad}  <joint name="{joint.name}" type="{kind}" axis="{_fmt(joint.axis)}" '
                     f'range="{lower:.9g} {upper:.9g}" class="{kind}"/>')
    for vis in link.visuals:
        lines.append(f'{pad}  <geom class="robot_visual" mesh="{vis.mesh[:-4]}" '
                     f'pos="{_fmt(vis.xyz)}" quat="{_fmt(_rpy_quat(vis.rpy))}"/>')
    if short == "gripper_link":  # the palm: a box that stops objects entering the wrist
        lines.append(f'{pad}  <geom name="palm_collision" class="robot_collision" type="box" '
                     f'size="0.012 0.03 0.02" pos="0.025 0 0"/>')
        # wrist camera on top of the gripper, looking along the fingers
        lines.append(f'{pad}  <camera name="wrist" pos="0.0 0 0.045" xyaxes="0 -1 0 0.5 0 0.866" fovy="75"/>')
    if short in ("left_finger_link", "right_finger_link"):
        side = 1.0 if short.startswith("left") else -1.0
        # pad: 3.6 cm along the approach axis, 2.2 cm wide, 6 mm thick; inner face at q - inset
        lines.append(f'{pad}  <geom name="{short.removesuffix("_link")}_pad" class="finger_pad" type="box" '
                     f'size="0.018 0.003 0.011" pos="0.025 {_fmt(-side * (FINGER_INSET - 0.003))} 0"/>')
    if short == "ee_gripper_link":
        lines.append(f'{pad}  <site name="{SITE}" quat="{_fmt(_SITE_QUAT)}" size="0.01" rgba="1 0 0 1" group="5"/>')
    for child in robot.child_joints(name):
        if child.type == "continuous":  # the gripper servo horn: rigid here
            child = urdf.Joint(child.name, "fixed", child.parent, child.child, child.xyz, child.rpy, child.axis)
        lines.append(_link_xml(robot, child.child, child, depth + 1))
    lines.append(f"{pad}</body>")
    return "\n".join(lines)


@dataclass(frozen=True)
class RobotXML:
    defaults: str
    assets: str
    body: str
    actuators: str


def robot_xml() -> RobotXML:
    """MJCF fragments of the WidowX-250s, base at the parent frame's origin facing +x."""
    robot = urdf.load_xacro(assets.urdf_xacro())
    mesh_dir = assets.mesh_dir()
    meshes = sorted({v.mesh: v.scale for link in robot.links.values() for v in link.visuals}.items())
    asset_lines = ['<material name="interbotix_black" rgba="0.12 0.12 0.13 1" specular="0.3" shininess="0.4"/>']
    for file, scale in meshes:
        path = mesh_dir / file
        if not path.is_file():
            raise FileNotFoundError(f"WidowX mesh missing: {path}; run `make setup`")
        asset_lines.append(f'<mesh name="{file[:-4]}" file="{path}" scale="{_fmt(scale)}"/>')
    defaults = """
    <default class="robot_visual"><geom type="mesh" contype="0" conaffinity="0" group="2" material="interbotix_black" density="0"/></default>
    <default class="robot_collision"><geom contype="2" conaffinity="1" group="3" rgba="0.5 0.5 0.5 0" density="0"/></default>
    <default class="finger_pad"><geom contype="2" conaffinity="1" group="3" friction="1.5 0.02 0.002" condim="4" solref="0.004 1" rgba="0.2 0.2 0.2 0" density="0"/></default>
    <default class="hinge"><joint armature="0.02" damping="0.1" frictionloss="0.01"/></default>
    <default class="slide"><joint armature="0.01" damping="1"/></default>"""
    act = []
    for name, (kp, kv) in zip(ARM_JOINTS, _ARM_GAINS):
        act.append(f'<position name="{name}" joint="{name}" kp="{kp}" kv="{kv}" inheritrange="1"/>')
    for name in FINGER_JOINTS:
        kp, kv = _FINGER_GAINS
        act.append(f'<position name="{name}" joint="{name}" kp="{kp}" kv="{kv}" inheritrange="1" '
                   f'forcerange="-{_FINGER_FORCE} {_FINGER_FORCE}"/>')
    return RobotXML(defaults, "\n".join(asset_lines), _link_xml(robot, robot.root(), None, 2), "\n".join(act))


def enable_gravity_compensation(spec: mujoco.MjSpec) -> None:
    """gravcomp = 1 on every robot body (must happen before compiling: run-time edits of
    model.body_gravcomp have no effect)."""
    for body in spec.bodies:
        if body.name.startswith(PREFIX):
            body.gravcomp = 1.0


class WidowXController:
    """Maps 7-DoF end-effector delta actions to joint position targets (10 Hz).

    Position deltas apply to the measured gripper position; orientation deltas apply to
    the *commanded* orientation (sim version 2), so a tilt that a contact pushes into the
    wrist is undone by the servos instead of becoming the next setpoint. The commanded
    orientation starts at the measured one and is exposed as `commanded_rpy()`."""

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData):
        self.model, self.data = model, data
        self.arm_qpos = np.array([model.joint(n).qposadr[0] for n in ARM_JOINTS])
        self.arm_dof = np.array([model.joint(n).dofadr[0] for n in ARM_JOINTS])
        self.finger_qpos = np.array([model.joint(n).qposadr[0] for n in FINGER_JOINTS])
        self.arm_act = np.array([model.actuator(n).id for n in ARM_JOINTS])
        self.finger_act = np.array([model.actuator(n).id for n in FINGER_JOINTS])
        self.arm_range = model.jnt_range[[model.joint(n).id for n in ARM_JOINTS]].copy()  # (6, 2)
        self.finger_range = model.jnt_range[model.joint(FINGER_JOINTS[0]).id].copy()  # (2,) left
        self.site = model.site(SITE).id
        self._ik_data = mujoco.MjData(model)
        self._jacp = np.zeros((3, model.nv))
        self._jacr = np.zeros((3, model.nv))
        self._command_rot: np.ndarray | None = None

    # -- state -------------------------------------------------------------------------
    def reset(self, arm_q: np.ndarray = HOME, opening: float = 1.0, command_rot: np.ndarray | None = None) -> None:
        """Put the arm at `arm_q` (6,) with servos holding it, gripper at `opening`;
        `command_rot` (3, 3) is the commanded orientation (None: the measured one at the
        first action)."""
        q_finger = self._finger_target(opening)
        self.data.qpos[self.arm_qpos] = arm_q
        self.data.qpos[self.finger_qpos] = (q_finger, -q_finger)
        self.data.ctrl[self.arm_act] = arm_q
        self.data.ctrl[self.finger_act] = (q_finger, -q_finger)
        self._command_rot = None if command_rot is None else np.array(command_rot, dtype=np.float64)

    def command_rot(self) -> np.ndarray:
        """(3, 3) commanded gripper orientation (the measured one until the first action)."""
        return self.ee_pose()[1] if self._command_rot is None else self._command_rot.copy()

    def commanded_rpy(self) -> np.ndarray:
        """(3,) float32 roll, pitch, yaw of the commanded orientation."""
        return mat_to_euler(self.command_rot()).astype(np.float32)

    def ee_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """Gripper site (position (3,), rotation (3, 3)) in the world frame."""
        return self.data.site_xpos[self.site].copy(), self.data.site_xmat[self.site].reshape(3, 3).copy()

    def gripper_opening(self) -> float:
        lo, hi = self.finger_range
        return float(np.clip((self.data.qpos[self.finger_qpos[0]] - lo) / (hi - lo), 0.0, 1.0))

    def state(self) -> np.ndarray:
        """(7,) float32 [x, y, z, roll, pitch, yaw, gripper opening]."""
        pos, rot = self.ee_pose()
        return np.concatenate([pos, mat_to_euler(rot), [self.gripper_opening()]]).astype(np.float32)

    def joints(self) -> np.ndarray:
        """(8,) float32: 6 arm joint angles + 2 finger slides."""
        return np.concatenate([self.data.qpos[self.arm_qpos], self.data.qpos[self.finger_qpos]]).astype(np.float32)

    # -- control -----------------------------------------------------------------------
    def _finger_target(self, opening: float) -> float:
        lo, hi = self.finger_range
        return float(lo + np.clip(opening, 0.0, 1.0) * (hi - lo))

    def apply_action(self, action: np.ndarray) -> np.ndarray:
        """Set servo targets for one control step; returns the (7,) action as applied
        (deltas clipped to the per-step limits)."""
        applied = np.asarray(action, dtype=np.float64).copy()
        applied[:3] = np.clip(applied[:3], -MAX_DPOS, MAX_DPOS)
        applied[3:6] = np.clip(applied[3:6], -MAX_DROT, MAX_DROT)
        applied[6] = np.clip(applied[6], 0.0, 1.0)
        pos, _ = self.ee_pose()
        target_pos = pos + applied[:3]
        target_rot = euler_to_mat(wrap_angle(mat_to_euler(self.command_rot()) + applied[3:6]))
        self._command_rot = target_rot
        self.data.ctrl[self.arm_act] = self.solve_ik(target_pos, target_rot, self.data.qpos[self.arm_qpos])
        q_finger = self._finger_target(applied[6])
        self.data.ctrl[self.finger_act] = (q_finger, -q_finger)
        return applied.astype(np.float32)

    def solve_ik(self, target_pos: np.ndarray, target_rot: np.ndarray, q0: np.ndarray,
                 iterations: int = 10, damping: float = 0.05, tol: float = 1e-4) -> np.ndarray:
        """Damped least-squares IK for the site pose; returns (6,) arm angles within limits."""
        ik = self._ik_data
        ik.qpos[:] = self.data.qpos
        q = np.clip(np.asarray(q0, dtype=np.float64), self.arm_range[:, 0], self.arm_range[:, 1])
        for _ in range(iterations):
            ik.qpos[self.arm_qpos] = q
            mujoco.mj_kinematics(self.model, ik)
            mujoco.mj_comPos(self.model, ik)
            err = np.concatenate([target_pos - ik.site_xpos[self.site],
                                  rotation_error(target_rot, ik.site_xmat[self.site].reshape(3, 3))])
            if np.linalg.norm(err) < tol:
                break
            mujoco.mj_jacSite(self.model, ik, self._jacp, self._jacr, self.site)
            jac = np.vstack([self._jacp[:, self.arm_dof], self._jacr[:, self.arm_dof]])  # (6, 6)
            dq = jac.T @ np.linalg.solve(jac @ jac.T + damping**2 * np.eye(6), err)
            q = np.clip(q + dq, self.arm_range[:, 0], self.arm_range[:, 1])
        return q
