"""Scripted expert: plans a top-down grasp and a placement from object poses and drives
the env with end-effector deltas; it re-plans when the placement object moves.

Variation (`ScriptedExpert(variation=...)`, recorded in the dataset's info.json):
"none" (the default since expert version 2) uses the same heights, offsets, speed and
timing in every episode, so the action is a function of what the robot observes and a
policy can imitate it; "random" draws them per episode (version 1's behaviour), which
the observation does not reveal. Orientation deltas are relative to the commanded
orientation (info["commanded_rpy"]); the gripper turns to the yaw equivalent (mod pi: a
two-finger grasp is symmetric under a half turn) nearest to its current one, within
+-MAX_SITE_YAW, so the state's yaw never wraps.

`run_expert_episode(env, task, instruction, seed)` runs one episode and returns the
frames, states and actions (what the recorder stores)."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from intentionvla.sim import robot
from intentionvla.sim.objects import ObjectSpec, get_object
from intentionvla.sim.rotations import quat_to_mat, quat_yaw, wrap_angle

MIN_SITE_Z = 0.0165  # the finger pads reach 1.55 cm below the gripper site
POS_TOL = 0.006  # m: a waypoint counts as reached
GRASP_TOL = 0.0025  # m: tighter for the grasp point
YAW_TOL = 0.06  # rad
PHASE_TIMEOUT = 45  # control steps before a phase gives up waiting
MOVING_M = 0.002  # the placement moved more than this since the last call: it is moving
MAX_ACCEL = 0.012  # m per step^2: change of the position delta between steps (smooth starts/stops)
EXPERT_VERSION = 3  # 2: deterministic, commanded-orientation deltas; 3: yaw nearest the current one
VARIATIONS = ("none", "random")
MAX_SITE_YAW = np.pi / 2 + 0.6  # rad: the state's yaw stays well inside +-pi (no wrap)


@dataclass(frozen=True)
class ExpertParams:
    """Per-episode randomization of the demonstration."""

    approach_height: float  # above the grasp point (m)
    carry_height: float  # absolute site height while carrying (m)
    grasp_offset: float  # along the object's long axis, fraction of its half length
    grasp_depth: float  # extra depth below the nominal grasp height (m)
    place_offset: tuple[float, float]  # in the placement footprint, fraction of its half size
    place_yaw_noise: float  # rad, for "on" placements
    release_gap: float  # height of the object's bottom above the surface at release (m)
    speed: float  # fraction of the per-step delta limits
    close_steps: int
    open_steps: int

    @staticmethod
    def nominal() -> ExpertParams:
        """The middle of every range of `sample` (variation "none")."""
        return ExpertParams(approach_height=0.08, carry_height=0.145, grasp_offset=0.0, grasp_depth=0.0015,
                            place_offset=(0.0, 0.0), place_yaw_noise=0.0, release_gap=0.014, speed=0.85,
                            close_steps=5, open_steps=4)

    @staticmethod
    def sample(rng: np.random.Generator) -> ExpertParams:
        return ExpertParams(
            approach_height=float(rng.uniform(0.06, 0.10)), carry_height=float(rng.uniform(0.13, 0.16)),
            grasp_offset=float(rng.uniform(-0.3, 0.3)), grasp_depth=float(rng.uniform(0.0, 0.003)),
            place_offset=tuple(rng.uniform(-0.3, 0.3, size=2)), place_yaw_noise=float(rng.uniform(-0.15, 0.15)),
            release_gap=float(rng.uniform(0.008, 0.02)), speed=float(rng.uniform(0.65, 1.0)),
            close_steps=int(rng.integers(4, 7)), open_steps=int(rng.integers(3, 6)),
        )


def _box_points(spec: ObjectSpec, pose: np.ndarray) -> np.ndarray:
    """(8, 3) world corners of an object's bounding box at pose (7,) xyz + quat."""
    signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
    return (signs * spec.box_half + spec.box_center) @ quat_to_mat(pose[3:]).T + pose[:3]


def _nearest_equivalent(angle: float, reference: float, period: float = np.pi) -> float:
    """`angle + k * period` closest to `reference`."""
    return float(reference + (angle - reference + period / 2) % period - period / 2)


def _gripper_yaw(angle: float, current: float) -> float:
    """The gripper yaw equivalent to `angle` (mod pi: the fingers are symmetric) nearest to
    the `current` yaw, so a policy that has started turning one way is told to go on that
    way (a function of what it observes); kept within +-MAX_SITE_YAW, away from the +-pi wrap."""
    yaw = _nearest_equivalent(angle, current)
    return yaw - np.pi * np.sign(yaw) if abs(yaw) > MAX_SITE_YAW else yaw


@dataclass
class _Plan:
    phase: str = "approach"
    phase_steps: int = 0
    grasp_xy: np.ndarray = field(default_factory=lambda: np.zeros(2))
    grasp_z: float = 0.0
    grasp_yaw: float = 0.0
    held_offset: np.ndarray = field(default_factory=lambda: np.zeros(2))  # object centre in site frame (xy)
    held_height: float = 0.0  # site height above the held object's bottom
    held_yaw_offset: float = 0.0  # held object's yaw minus the site's yaw
    attempts: int = 0


class ScriptedExpert:
    """approach -> descend -> close -> lift ->
    carry -> lower -> release -> retreat."""

    def __init__(self, rng: np.random.Generator | None = None, variation: str = "none"):
        if variation not in VARIATIONS:
            raise ValueError(f"expert variation must be one of {VARIATIONS}, got {variation!r}")
        self.rng = rng or np.random.default_rng(0)
        self.variation = variation

    def reset(self, task, rng: np.random.Generator | None = None) -> None:
        """A new episode of `task` (sim.tasks.Task; the env's `task` after its reset)."""
        if rng is not None:
            self.rng = rng
        self.task = task
        self.target, self.placement = get_object(task.target), get_object(task.placement)
        self.params = ExpertParams.sample(self.rng) if self.variation == "random" else ExpertParams.nominal()
        self.plan = _Plan()
        self.last_dpos = np.zeros(3)
        self.last_placement: np.ndarray | None = None  # the placement's pose at the previous call

    # -- geometry from observations ------------------------------------------------------
    def _plan_grasp(self, pose: np.ndarray, ee_yaw: float) -> None:
        spec, p = self.target, self.params
        rot = quat_to_mat(pose[3:])
        along = p.grasp_offset * max(spec.box_half[0] - spec.grasp_width / 2, 0.0)
        point = pose[:3] + rot @ (spec.box_center + np.array([along, 0.0, 0.0]))
        bottom = _box_points(spec, pose)[:, 2].min()
        self.plan.grasp_xy = point[:2]
        self.plan.grasp_z = max(bottom + spec.grasp_height - p.grasp_depth, MIN_SITE_Z)
        # fingers (site y) across the object's local y: site yaw = object yaw (mod pi)
        self.plan.grasp_yaw = _gripper_yaw(quat_yaw(pose[3:]), ee_yaw)

    def _place_target(self, poses: dict) -> tuple[np.ndarray, float]:
        """Site (x, y, z) and yaw that put the held object on / in the placement object."""
        spec, p, plan = self.placement, self.params, self.plan
        pose = poses[spec.name]
        rot, yaw = quat_to_mat(pose[3:]), quat_yaw(pose[3:])
        if self.task.relation == "on":
            center = np.asarray(spec.surface["center"], float)
            half = np.asarray(spec.surface["half"], float) - 0.25 * self.target.box_half[:2].min()
            top = spec.surface["top"]
        else:
            center = np.zeros(2)
            half = np.maximum(np.asarray(spec.container["half"]) - self.target.box_half[:2] - 0.015, 0.0)
            top = spec.container["floor"]
        local = np.array([*(center + np.asarray(p.place_offset) * np.maximum(half, 0.0)), top])
        goal = pose[:3] + rot @ local
        # turn the held object to the placement's axis (mod pi), the smaller way
        object_yaw = plan.grasp_yaw + plan.held_yaw_offset
        aligned = _nearest_equivalent(yaw + (p.place_yaw_noise if self.task.relation == "on" else 0.0), object_yaw)
        site_yaw = _gripper_yaw(plan.grasp_yaw + (aligned - object_yaw), self.command_rpy[2])  # mod pi holds it too
        c, s = np.cos(site_yaw), np.sin(site_yaw)
        xy = goal[:2] - np.array([[c, -s], [s, c]]) @ plan.held_offset
        return np.array([xy[0], xy[1], goal[2] + plan.held_height + p.release_gap]), site_yaw

    # -- control ---------------------------------------------------------------------------
    def _drive(self, state: np.ndarray, pos: np.ndarray, yaw: float | None, gripper: float,
               tol: float = POS_TOL) -> tuple[np.ndarray, bool]:
        """Position delta from the measured position; orientation delta from the commanded
        orientation (level, at `yaw`; None holds the commanded yaw)."""
        speed, command = self.params.speed, self.command_rpy
        dpos = np.clip(pos - state[:3], -robot.MAX_DPOS * speed, robot.MAX_DPOS * speed)
        braking = (np.sign(dpos) == np.sign(self.last_dpos)) & (np.abs(dpos) <= np.abs(self.last_dpos))
        dpos = np.where(braking, dpos, np.clip(dpos, self.last_dpos - MAX_ACCEL, self.last_dpos + MAX_ACCEL))
        self.last_dpos = dpos  # accelerate gently, brake at once
        yaw = command[2] if yaw is None else yaw
        dyaw = float(np.clip(wrap_angle(yaw - command[2]), -robot.MAX_DROT * speed, robot.MAX_DROT * speed))
        drp = np.clip(-wrap_angle(command[:2]), -robot.MAX_DROT, robot.MAX_DROT)  # keep pointing down
        reached = np.linalg.norm(pos - state[:3]) < tol and abs(wrap_angle(yaw - state[5])) < YAW_TOL
        return np.array([*dpos, *drp, dyaw, gripper], dtype=np.float32), reached

    def _next(self, phase: str) -> None:
        self.plan.phase, self.plan.phase_steps = phase, 0

    def act(self, obs: dict, info: dict) -> np.ndarray:
        """(7,) action for the current observation."""
        state, poses, plan, p = obs["state"].astype(np.float64), info["object_poses"], self.plan, self.params
        self.command_rpy = np.asarray(info.get("commanded_rpy", state[3:6]), dtype=np.float64)
        plan.phase_steps += 1
        timeout = plan.phase_steps > PHASE_TIMEOUT
        target_pose = poses[self.target.name]
        placement_pose = np.asarray(poses[self.placement.name][:3], dtype=np.float64)
        placement_moving = (self.last_placement is not None
                            and np.linalg.norm(placement_pose - self.last_placement) > MOVING_M)
        self.last_placement = placement_pose
        if plan.phase in ("approach", "descend"):
            self._plan_grasp(target_pose, self.command_rpy[2])
        if plan.phase == "approach":
            goal = np.array([*plan.grasp_xy, plan.grasp_z + p.approach_height])
            if np.linalg.norm(goal[:2] - state[:2]) > 0.03:  # travel above everything else
                goal[2] = max(goal[2], self._clear_height(poses) + 0.02)
            action, reached = self._drive(state, goal, plan.grasp_yaw, 1.0)
            if reached or timeout:
                self._next("descend")
            return action
        if plan.phase == "descend":
            action, reached = self._drive(state, np.array([*plan.grasp_xy, plan.grasp_z]), plan.grasp_yaw, 1.0,
                                          tol=GRASP_TOL)
            if reached or timeout:
                self._next("close")
            return action
        if plan.phase == "close":  # at the grasp point
            action, _ = self._drive(state, np.array([*plan.grasp_xy, plan.grasp_z]), plan.grasp_yaw, 0.0)
            if plan.phase_steps >= p.close_steps:
                self._next("lift")
            return action
        if plan.phase == "lift":
            action, reached = self._drive(state, np.array([*plan.grasp_xy, p.carry_height]), plan.grasp_yaw, 0.0)
            if reached or timeout:
                if not info["grasped"] and plan.attempts < 2:  # missed: try again
                    plan.attempts += 1
                    self._next("approach")
                else:
                    self._remember_hold(state, target_pose)
                    self._next("carry")
            return action
        if plan.phase in ("carry", "lower"):
            goal, yaw = self._place_target(poses)
            if plan.phase == "carry":
                carry = max(p.carry_height, self._clear_height(poses) + plan.held_height + 0.02)
                action, reached = self._drive(state, np.array([*goal[:2], carry]), yaw, 0.0)
                if reached or timeout:
                    self._next("lower")
                return action
            if np.linalg.norm(goal[:2] - state[:2]) > 0.025:  # the placement moved: re-target
                self._next("carry")
            action, reached = self._drive(state, goal, yaw, 0.0)
            if (reached and not placement_moving) or timeout:  # a moving hand: hold on until it stops
                self._next("release")
            return action
        if plan.phase == "release":
            action, _ = self._drive(state, state[:3], None, 1.0)
            action[:6] = 0.0
            if plan.phase_steps >= p.open_steps:
                self._next("retreat")
            return action
        action, _ = self._drive(state, np.array([*state[:2], p.carry_height]), None, 1.0)  # retreat
        return action

    def _clear_height(self, poses: dict) -> float:
        """Site height at which the fingers pass over every object but the target."""
        tops = [_box_points(get_object(n), pose)[:, 2].max() for n, pose in poses.items() if n != self.target.name]
        return max(tops) + 0.0155 + 0.02

    def _remember_hold(self, state: np.ndarray, pose: np.ndarray) -> None:
        """Where the object sits in the gripper (after the lift, so slip is included)."""
        plan = self.plan
        points = _box_points(self.target, pose)
        center = points.mean(0)
        c, s = np.cos(state[5]), np.sin(state[5])
        plan.held_offset = np.array([[c, s], [-s, c]]) @ (center[:2] - state[:2])
        plan.held_height = float(state[2] - points[:, 2].min())
        plan.held_yaw_offset = float(wrap_angle(quat_yaw(pose[3:]) - state[5]))


@dataclass
class EpisodeRollout:
    """One expert episode: frame t holds the observation before action t."""

    task_id: str
    instruction: str
    instruction_kind: str
    seed: int
    success: bool
    num_steps: int
    object_names: list[str]
    target_object: str
    placement_object: str
    calibration: dict  # {camera: calib} at reset
    images: dict[str, np.ndarray]  # camera -> (T, H, W, 3) uint8 (empty if record=False)
    states: np.ndarray  # (T, 7) float32
    joints: np.ndarray  # (T, 8) float32
    actions: np.ndarray  # (T, 7) float32, as applied (clipped)
    gt_boxes: np.ndarray | None  # (T, num_objects, 4) float32 xyxy (NaN if unseen), if env.want_boxes
    object_poses: np.ndarray  # (T, num_objects, 7) float32
    grasped: np.ndarray  # (T,) bool


def run_expert_episode(env, task: str, instruction: str | None = None, seed: int = 0,
                       record: bool = True, instruction_kind: str | None = None,
                       variation: str = "none") -> EpisodeRollout:
    """Reset `env` to (task, instruction, seed), run the scripted expert until success or
    the task's time limit, and collect the frames (images only when `record`)."""
    options = {"task": task, "instruction": instruction, "instruction_kind": instruction_kind}
    obs, info = env.reset(seed=seed, options={k: v for k, v in options.items() if v is not None})
    expert = ScriptedExpert(variation=variation)
    expert.reset(env.task, np.random.default_rng(seed))  # as the recorder does: same seed, same demo
    names = info["object_names"]
    images = {cam: [] for cam in obs["images"]}
    states, joints, actions, boxes, poses, grasped = [], [], [], [], [], []
    calibration = info["calibration"]
    done = False
    while not done:
        action = expert.act(obs, info)
        if record:
            for cam, img in obs["images"].items():
                images[cam].append(img)
        states.append(obs["state"])
        joints.append(obs["joints"])
        if info["gt_boxes"]:
            boxes.append(np.stack([info["gt_boxes"][n] for n in names]))
        poses.append(np.stack([info["object_poses"][n] for n in names]).astype(np.float32))
        grasped.append(info["grasped"])
        obs, _, terminated, truncated, info = env.step(action)
        actions.append(info["applied_action"])
        done = terminated or truncated
    return EpisodeRollout(
        task_id=task, instruction=info["instruction"], instruction_kind=info["instruction_kind"], seed=seed,
        success=bool(info["success"]), num_steps=len(actions), object_names=list(names),
        target_object=info["target_object"], placement_object=info["placement_object"], calibration=calibration,
        images={cam: np.stack(v) for cam, v in images.items()} if record else {},
        states=np.stack(states), joints=np.stack(joints), actions=np.stack(actions).astype(np.float32),
        gt_boxes=np.stack(boxes) if boxes else None, object_poses=np.stack(poses), grasped=np.array(grasped),
    )
