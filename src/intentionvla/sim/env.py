"""IntentionSimEnv: the WidowX-250s tabletop protocol of the IntentionVLA paper as a
gymnasium environment (10 Hz end-effector delta control, 5 objects per episode)."""
from __future__ import annotations

import copy
import dataclasses
from collections import OrderedDict
from dataclasses import dataclass
from typing import ClassVar

import gymnasium as gym
import mujoco
import numpy as np

from intentionvla.core.schema import ACTION_DIM, CAMERA, CAMERAS, IMAGE_SIZE, STATE_DIM
from intentionvla.sim import robot, scene, variation
from intentionvla.sim.calibration import camera_calibration
from intentionvla.sim.objects import (
    APPEARANCES,
    LayoutBounds,
    ObjectSpec,
    footprint_corners,
    get_object,
    pose_fits,
    sample_layout,
)
from intentionvla.sim.rotations import euler_to_mat, quat_yaw, yaw_quat
from intentionvla.sim.success import SuccessChecker, SuccessConfig
from intentionvla.sim.tasks import Task, get_task

NUM_OBJECTS = 5  # the task's two + three distractors
NUM_DISTRACTORS = NUM_OBJECTS - 2
START_EE = np.array([0.22, 0.0, 0.17])  # mean start position of the gripper (m)
MOVE_STEPS = (10, 35)  # a moving hand's "reach" move starts in this step range
CARRY_DELAY = (3, 10)  # its "carry" move starts this many steps after the held target leaves the table
LIFTED_Z = 0.03  # m: the target's height above the table at which it counts as carried
MOVE_DURATION = 8  # control steps the move takes
MOVE_DISTANCE = (0.06, 0.2)  # m
MOVE_MARGIN = 0.012  # m of free space kept around objects by the moving hand
SETTLE_STEPS = 100  # physics steps after reset (objects come to rest)
APPEARANCE_STREAM = 0x6170  # the appearance draw's seed word, apart from the layout's stream
ACTION_LOW = np.array([-robot.MAX_DPOS] * 3 + [-robot.MAX_DROT] * 3 + [0.0], dtype=np.float32)
# info["environment_state"]: the true poses of the task's two objects (privileged; what the
# ladder's rung 0 conditions on, recorded as observation.environment_state). Yaw enters as
# (cos 2yaw, sin 2yaw): continuous, and blind to the half turn a two-finger grasp ignores.
# The layout model.object_poses reads (a test keeps the two equal).
ENVIRONMENT_STATE_NAMES = [f"{obj}_{field}" for obj in ("target", "placement")
                           for field in ("x", "y", "z", "cos2yaw", "sin2yaw")]
ACTION_HIGH = np.array([robot.MAX_DPOS] * 3 + [robot.MAX_DROT] * 3 + [1.0], dtype=np.float32)


@dataclass
class HandMove:
    """One kinematic glide of a mocap body from `start` to `end` (x, y, yaw)."""

    step: int | None  # control step at which the move starts (None: not triggered yet)
    phase: str = "reach"  # objects.MOVE_PHASES
    delay: int = 0  # "carry": steps from the target's lift-off to the move's start
    start: np.ndarray | None = None
    end: np.ndarray | None = None
    done: bool = False

    def pose_at(self, alpha: float) -> tuple[np.ndarray, float]:
        a = 0.5 - 0.5 * np.cos(np.pi * np.clip(alpha, 0.0, 1.0))  # smooth in and out
        xy = (1 - a) * self.start[:2] + a * self.end[:2]
        dyaw = (self.end[2] - self.start[2] + np.pi) % (2 * np.pi) - np.pi
        return xy, float(self.start[2] + a * dyaw)


class _RendererCache:
    """A few mujoco.Renderer objects, keyed by model (contexts are costly to create)."""

    def __init__(self, size: int = 4):
        self.size, self.items = size, OrderedDict()

    def get(self, model: mujoco.MjModel, height: int, width: int) -> mujoco.Renderer:
        key = (id(model), height, width)
        if key in self.items:
            self.items.move_to_end(key)
            return self.items[key][1]
        renderer = mujoco.Renderer(model, height, width)
        self.items[key] = (model, renderer)  # keep the model alive while cached
        while len(self.items) > self.size:
            self.items.popitem(last=False)[1][1].close()
        return renderer

    def close(self) -> None:
        for _, renderer in self.items.values():
            renderer.close()
        self.items.clear()


class IntentionSimEnv(gym.Env):
    """Observation {"images": {cam: (H, W, 3) uint8}, "state": (7,) f32, "joints": (8,) f32}
    (+ "depth": {cam: (H, W) f32 metres} when depth=True); action (7,) as in
    docs/architecture.md. `gt_boxes=True` adds segmentation boxes of the front camera to
    info (one extra render per step)."""

    metadata: ClassVar[dict] = {"render_modes": ["rgb_array"], "render_fps": robot.CONTROL_HZ}

    def __init__(self, cameras: tuple[str, ...] = (CAMERA,), image_size: int | tuple[int, int] = IMAGE_SIZE,
                 gt_boxes: bool = False, depth: bool = False, shadows: bool = False,
                 task: str | None = None, render_mode: str | None = "rgb_array",
                 success_config: SuccessConfig | None = None, appearances: str = "fixed",
                 randomize: tuple[str, ...] = ()):
        unknown = [c for c in cameras if c not in CAMERAS]
        if unknown:  # cameras=() renders nothing (fast expert evaluation)
            raise ValueError(f"unknown cameras {unknown}; valid: {', '.join(CAMERAS)}")
        self.height, self.width = (image_size, image_size) if isinstance(image_size, int) else tuple(image_size)
        if self.height < 16 or self.width < 16:
            raise ValueError(f"image_size must be at least 16x16, got {self.height}x{self.width}")
        self.cameras, self.want_boxes, self.want_depth, self.shadows = tuple(cameras), gt_boxes, depth, shadows
        self.default_task, self.render_mode = task, render_mode
        if appearances not in APPEARANCES:
            raise ValueError(f"appearances must be one of {list(APPEARANCES)}, got {appearances!r}")
        self.vary_appearances = appearances == "varied"
        self.randomize = variation.parse_factors(randomize)
        self.success_config = success_config or SuccessConfig()
        if task is not None:
            get_task(task)
        image = gym.spaces.Box(0, 255, (self.height, self.width, 3), np.uint8)
        self.observation_space = gym.spaces.Dict({
            "images": gym.spaces.Dict({c: image for c in self.cameras}),
            "state": gym.spaces.Box(-np.inf, np.inf, (STATE_DIM,), np.float32),
            "joints": gym.spaces.Box(-np.inf, np.inf, (8,), np.float32),
        })
        self.action_space = gym.spaces.Box(ACTION_LOW, ACTION_HIGH, dtype=np.float32)
        self._renderers = _RendererCache()
        self.model: mujoco.MjModel | None = None
        self.data: mujoco.MjData | None = None

    # -- episode set-up ----------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        options = dict(options or {})
        task_id = options.get("task", self.default_task)
        if task_id is None:
            raise ValueError("reset needs options={'task': TASK_ID}; see `intentionvla sim tasks`")
        # a Task itself: a scene outside the registry (sim.tasks.grounding_task)
        self.task = task_id if isinstance(task_id, Task) else get_task(task_id)
        self.instruction = options.get("instruction") or self.task.direct
        if not isinstance(self.instruction, str):
            raise TypeError(f"instruction must be a string, got {type(self.instruction).__name__}")
        self.instruction_kind = options.get("instruction_kind") or self.task.kind_of(self.instruction) or "unseen"
        rng = self.np_random

        pool = list(self.task.distractors)
        picks = rng.choice(len(pool), NUM_DISTRACTORS, replace=False)
        self.object_names = [self.task.target, self.task.placement, *(pool[i] for i in picks)]
        self.specs: list[ObjectSpec] = [get_object(n) for n in self.object_names]
        self.appearances = self._pick_appearances(seed)
        self.specs = [spec.appearance(k) for spec, k in zip(self.specs, self.appearances)]
        self.model = scene.build_model(tuple(self.object_names), self.width, self.height, self.shadows,
                                       self.appearances)
        self.variation = variation.draw(self.randomize, seed if seed is not None else int(rng.integers(2**31)),
                                        self.model) if self.randomize else {}
        if self.variation:  # vary a copy: the cached model stays as compiled
            self.model = copy.deepcopy(self.model)
            variation.apply(self.model, self.variation)
        self.data = mujoco.MjData(self.model)
        self.controller = robot.WidowXController(self.model, self.data)
        self.renderer = self._renderers.get(self.model, self.height, self.width)
        self._index_objects()

        self.bounds = LayoutBounds()
        for spec, (x, y, yaw) in zip(self.specs, sample_layout(self.specs, rng, self.bounds, num_reachable=2)):
            self._set_object_pose(spec, np.array([x, y, 0.0005 if spec.movable else 0.0]), yaw)
        start = START_EE + rng.uniform([-0.03, -0.05, -0.02], [0.03, 0.05, 0.03])
        start_rot = euler_to_mat(np.array([0.0, 0.0, rng.uniform(-0.3, 0.3)]))
        self.controller.reset(robot.HOME)
        mujoco.mj_forward(self.model, self.data)
        self.controller.reset(self.controller.solve_ik(start, start_rot, robot.HOME, iterations=50),
                              command_rot=start_rot)
        mujoco.mj_step(self.model, self.data, nstep=SETTLE_STEPS)
        self.data.time = 0.0

        placement = get_object(self.task.placement)
        self.hand_moves = [HandMove(step=int(rng.integers(*MOVE_STEPS))) if phase == "reach"
                           else HandMove(step=None, phase=phase, delay=int(rng.integers(*CARRY_DELAY)))
                           for phase in placement.moves]
        self.success = SuccessChecker(self.model, get_object(self.task.target), placement,
                                      self.task.relation, self.success_config)
        self.steps, self.last_action = 0, np.zeros(ACTION_DIM, dtype=np.float32)
        self.last_action[6] = self.controller.gripper_opening()
        mujoco.mj_forward(self.model, self.data)
        self._static_calib = {c: camera_calibration(self.model, self.data, c, self.width, self.height)
                              for c in self.cameras if c == CAMERA}
        state = self.success.update(self.data)
        return self._observation(), self._info(state)

    def _pick_appearances(self, seed: int | None) -> tuple[int, ...]:
        """Each object's appearance: 0, or with varied appearances a random one of its own, drawn
        from a stream of the seed's apart from the layout's."""
        if not self.vary_appearances:
            return (0,) * len(self.specs)
        rng = self.np_random if seed is None else np.random.default_rng([seed, APPEARANCE_STREAM])
        return tuple(int(rng.integers(spec.num_appearances)) for spec in self.specs)

    def _index_objects(self) -> None:
        m = self.model
        self._body_ids = {s.name: m.body(s.body).id for s in self.specs}
        self._geom_object = np.full(m.ngeom, -1, dtype=np.int64)  # geom id -> object index
        for k, spec in enumerate(self.specs):
            self._geom_object[m.geom_bodyid == self._body_ids[spec.name]] = k
        self._pads = (m.geom("left_finger_pad").id, m.geom("right_finger_pad").id)

    def held_object(self) -> str | None:
        """The object held between both finger pads now (the first found), or None."""
        if self.data.ncon == 0:
            return None
        pairs = self.data.contact.geom[: self.data.ncon]  # (ncon, 2) geom ids
        touched = []
        for pad in self._pads:
            other = np.where(pairs[:, 0] == pad, pairs[:, 1], np.where(pairs[:, 1] == pad, pairs[:, 0], -1))
            touched.append({int(k) for k in self._geom_object[other[other >= 0]] if k >= 0})
        both = sorted(touched[0] & touched[1])
        return self.object_names[both[0]] if both else None

    def _set_object_pose(self, spec: ObjectSpec, pos: np.ndarray, yaw: float) -> None:
        body = self.model.body(spec.body)
        if spec.movable:
            adr = self.model.jnt_qposadr[body.jntadr[0]]
            self.data.qpos[adr:adr + 3] = pos
            self.data.qpos[adr + 3:adr + 7] = yaw_quat(yaw)
        else:
            mocap = self.model.body_mocapid[body.id]
            self.data.mocap_pos[mocap] = pos
            self.data.mocap_quat[mocap] = yaw_quat(yaw)

    # -- stepping ----------------------------------------------------------------------
    def step(self, action):
        if self.data is None:
            raise RuntimeError("call reset() before step()")
        action = np.asarray(action, dtype=np.float64)
        if action.shape != (ACTION_DIM,):
            raise ValueError(f"action must have shape ({ACTION_DIM},) [dx, dy, dz, droll, dpitch, dyaw, gripper], "
                             f"got shape {action.shape}")
        bad = np.flatnonzero(~np.isfinite(action))
        if bad.size:
            raise ValueError(f"action has non-finite values at indices {bad.tolist()}: {action.tolist()}")
        self.last_action = self.controller.apply_action(action)
        self._simulate()
        self.steps += 1
        state = self.success.update(self.data)
        terminated = state.success
        truncated = self.steps >= self.task.time_limit and not terminated
        return self._observation(), float(state.success), terminated, truncated, self._info(state)

    def _active_move(self) -> HandMove | None:
        """The placement's move under way at this step, if any (one at a time, the one under
        way or due first). A "carry" move is due `delay` steps after the held target leaves
        the table, and is dropped if the target is no longer held when it would start."""
        held = self.success.state.grasped
        lifted = self.data.xpos[self._body_ids[self.task.target]][2] > LIFTED_Z
        for m in self.hand_moves:
            if m.phase == "carry" and m.step is None and held and lifted:
                m.step = self.steps + m.delay
        due = [m for m in self.hand_moves if not m.done and m.step is not None and self.steps >= m.step]
        if not due:
            return None
        move = min(due, key=lambda m: (m.start is None, m.step))
        if move.phase == "carry" and move.start is None and not held:
            move.done = True  # let go before the move: nothing is carried any more
            return None
        return move

    def _simulate(self) -> None:
        move = self._active_move()
        if move is None:
            mujoco.mj_step(self.model, self.data, nstep=robot.SUBSTEPS)
            return
        spec = get_object(self.task.placement)
        mocap = self.model.body_mocapid[self._body_ids[spec.name]]
        if move.start is None:
            move.start = np.array([*self.data.mocap_pos[mocap][:2], quat_yaw(self.data.mocap_quat[mocap])])
            move.end = self._new_hand_pose(spec, move.start)
        for i in range(robot.SUBSTEPS):
            alpha = ((self.steps - move.step) * robot.SUBSTEPS + i + 1) / (MOVE_DURATION * robot.SUBSTEPS)
            xy, yaw = move.pose_at(alpha)
            self.data.mocap_pos[mocap][:2] = xy
            self.data.mocap_quat[mocap] = yaw_quat(yaw)
            mujoco.mj_step(self.model, self.data)
        move.done = self.steps + 1 - move.step >= MOVE_DURATION

    def _new_hand_pose(self, spec: ObjectSpec, start: np.ndarray) -> np.ndarray:
        """A pose MOVE_DISTANCE from the current one, clear of every other object (and of the
        target while it still lies on the table)."""
        bounds = dataclasses.replace(self.bounds, margin=MOVE_MARGIN)
        others = [footprint_corners(s, *self._pose2d(s), bounds.margin)
                  for s in self.specs if s.name not in (spec.name, self.task.target)]
        target = get_object(self.task.target)
        if self.data.xpos[self._body_ids[target.name]][2] < LIFTED_Z:  # still on the table
            others.append(footprint_corners(target, *self._pose2d(target), bounds.margin))
        rng = self.np_random
        for _ in range(500):
            angle, dist = rng.uniform(-np.pi, np.pi), rng.uniform(*MOVE_DISTANCE)
            pose = (start[0] + dist * np.cos(angle), start[1] + dist * np.sin(angle),
                    start[2] + rng.uniform(-0.4, 0.4))
            if pose_fits(spec, pose, bounds, others):
                return np.array(pose)
        return start.copy()  # boxed in: stay

    def _pose2d(self, spec: ObjectSpec) -> tuple[float, float, float]:
        body = self._body_ids[spec.name]
        pos = self.data.xpos[body]
        return float(pos[0]), float(pos[1]), quat_yaw(self.data.xquat[body])

    # -- observation and info ----------------------------------------------------------
    def _observation(self) -> dict:
        images = {}
        for cam in self.cameras:
            self.renderer.update_scene(self.data, cam)
            images[cam] = self.renderer.render().copy()
        obs = {"images": images, "state": self.controller.state(), "joints": self.controller.joints()}
        if self.want_depth:
            self.renderer.enable_depth_rendering()
            obs["depth"] = {}
            for cam in self.cameras:
                self.renderer.update_scene(self.data, cam)
                obs["depth"][cam] = self.renderer.render().astype(np.float32)
            self.renderer.disable_depth_rendering()
        return obs

    def gt_boxes(self, camera: str = CAMERA) -> dict[str, np.ndarray]:
        """Pixel xyxy float32 box per object from a segmentation render (NaN if unseen)."""
        self.renderer.enable_segmentation_rendering()
        self.renderer.update_scene(self.data, camera)
        seg = self.renderer.render()  # (H, W, 2) int32: (object id, object type)
        self.renderer.disable_segmentation_rendering()
        is_geom = seg[..., 1] == int(mujoco.mjtObj.mjOBJ_GEOM)  # int: enum compares are slow
        labels = np.where(is_geom, self._geom_object[np.clip(seg[..., 0], 0, None)], -1)
        boxes = {}
        for k, name in enumerate(self.object_names):
            ys, xs = np.nonzero(labels == k)
            boxes[name] = (np.array([xs.min(), ys.min(), xs.max() + 1, ys.max() + 1], dtype=np.float32)
                           if xs.size else np.full(4, np.nan, dtype=np.float32))
        return boxes

    def calibration(self) -> dict[str, dict]:
        calib = dict(self._static_calib)
        for cam in self.cameras:
            if cam not in calib:  # the wrist camera moves
                calib[cam] = camera_calibration(self.model, self.data, cam, self.width, self.height)
        return calib

    def object_poses(self) -> dict[str, np.ndarray]:
        """name -> (7,) float64 [x, y, z, qw, qx, qy, qz] of each object's body frame."""
        return {n: np.concatenate([self.data.xpos[b], self.data.xquat[b]]) for n, b in self._body_ids.items()}

    def environment_state(self) -> np.ndarray:
        """(10,) float32, see ENVIRONMENT_STATE_NAMES."""
        poses = self.object_poses()
        parts = []
        for name in (self.task.target, self.task.placement):
            yaw = 2.0 * quat_yaw(poses[name][3:])
            parts += [*poses[name][:3], np.cos(yaw), np.sin(yaw)]
        return np.asarray(parts, dtype=np.float32)

    def _info(self, state) -> dict:
        return {
            "task": self.task.task_id, "instruction": self.instruction,
            "instruction_kind": self.instruction_kind, "step": self.steps,
            "calibration": self.calibration(), "object_names": list(self.object_names),
            "appearances": list(self.appearances),
            "object_poses": self.object_poses(),
            "gt_boxes": self.gt_boxes() if self.want_boxes else {},
            "target_object": self.task.target, "placement_object": self.task.placement,
            "relation": self.task.relation, "success": bool(state.success), "grasped": bool(state.grasped),
            "placed": bool(state.placed), "held_object": self.held_object(),
            "applied_action": self.last_action.copy(),
            "commanded_rpy": self.controller.commanded_rpy(),
            "environment_state": self.environment_state(),
            "time_limit": self.task.time_limit,
            "scene_variation": self.variation,
        }

    def render(self):
        self.renderer.update_scene(self.data, self.cameras[0] if self.cameras else CAMERA)
        return self.renderer.render().copy()

    def close(self) -> None:
        self._renderers.close()
