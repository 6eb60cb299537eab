"""The IntentionSim room: an office desk with the WidowX-250s at its near edge, the
episode's objects, a fixed third-person 'front' camera (placed like the paper's D435i)
and a 'wrist' camera. Models are compiled per object set and cached."""
from __future__ import annotations

from functools import lru_cache

import mujoco
import numpy as np

from intentionvla.core.schema import CAMERA, IMAGE_SIZE
from intentionvla.sim import objects as objects_mod
from intentionvla.sim import robot
from intentionvla.sim.catalog_files import objects_file

TABLE_HALF = (0.45, 0.65)  # x, y half sizes of the desk top (m)
TABLE_CENTER_X = 0.32
TABLE_HEIGHT = 0.75  # the desk top is the world's z = 0; the floor is at -0.75
FRONT_CAMERA = {"pos": (0.86, -0.36, 0.48), "target": (0.31, 0.0, 0.0), "fovy": 58.0}


def look_at_xyaxes(pos, target, up=(0.0, 0.0, 1.0)) -> np.ndarray:
    """MuJoCo camera `xyaxes` (6,) for a camera at `pos` looking at `target`."""
    forward = np.asarray(target, float) - np.asarray(pos, float)
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, up)
    right /= np.linalg.norm(right)
    return np.concatenate([right, np.cross(right, forward)])


def _fmt(v) -> str:
    return " ".join(f"{float(x):.9g}" for x in np.ravel(v))


def _room_xml() -> str:
    hx, hy = TABLE_HALF
    cx, h = TABLE_CENTER_X, TABLE_HEIGHT
    legs = "\n".join(
        f'<geom type="box" size="0.025 0.025 {h / 2 - 0.015:.4f}" pos="{cx + sx * (hx - 0.05):.4f} '
        f'{sy * (hy - 0.05):.4f} {-h / 2 - 0.015:.4f}" material="metal"/>'
        for sx in (-1, 1) for sy in (-1, 1))
    cam = FRONT_CAMERA
    return f"""
    <light name="ceiling" pos="0.3 0 2.2" dir="0 0 -1" diffuse="0.7 0.7 0.68" specular="0.1 0.1 0.1" castshadow="true"/>
    <light name="window" pos="1.6 1.2 1.6" dir="-0.6 -0.5 -0.6" diffuse="0.35 0.35 0.38" castshadow="false"/>
    <geom name="floor" type="plane" size="4 4 0.1" pos="0 0 {-h}" material="floor"/>
    <geom name="wall_back" type="box" size="0.02 3 1.5" pos="2.2 0 {1.5 - h}" material="wall"/>
    <geom name="wall_side" type="box" size="3 0.02 1.5" pos="0 2.0 {1.5 - h}" material="wall"/>
    <geom name="wall_right" type="box" size="3 0.02 1.5" pos="0 -2.0 {1.5 - h}" material="wall"/>
    <geom name="window" type="box" size="0.005 0.6 0.45" pos="2.17 0.4 0.55" rgba="0.75 0.85 0.95 1"/>
    <geom name="shelf" type="box" size="0.18 0.45 0.6" pos="1.9 -1.2 {0.6 - h}" material="wood_dark"/>
    <geom name="monitor" type="box" size="0.02 0.26 0.16" pos="{cx + hx - 0.08} 0.42 0.28" rgba="0.08 0.08 0.09 1"/>
    <geom name="monitor_stand" type="box" size="0.05 0.05 0.06" pos="{cx + hx - 0.08} 0.42 0.06" material="metal"/>
    <geom name="table" type="box" size="{hx} {hy} 0.015" pos="{cx} 0 -0.015" material="desk" class="table"/>
    {legs}
    <camera name="{CAMERA}" pos="{_fmt(cam['pos'])}" xyaxes="{_fmt(look_at_xyaxes(cam['pos'], cam['target']))}" fovy="{cam['fovy']}"/>
    """


_ASSETS = """
    <texture name="desk" type="2d" builtin="flat" rgb1="0.62 0.45 0.30" rgb2="0.5 0.36 0.24" mark="random" random="0.08" width="256" height="256"/>
    <material name="desk" texture="desk" texrepeat="3 3" specular="0.15" shininess="0.2"/>
    <texture name="desk_laminate" type="2d" builtin="checker" rgb1="0.82 0.80 0.74" rgb2="0.78 0.76 0.70" width="256" height="256"/>
    <material name="desk_laminate" texture="desk_laminate" texrepeat="6 6" specular="0.3" shininess="0.4"/>
    <texture name="desk_grain" type="2d" builtin="gradient" rgb1="0.42 0.28 0.18" rgb2="0.30 0.19 0.12" mark="random" random="0.2" width="256" height="256"/>
    <material name="desk_grain" texture="desk_grain" texrepeat="2 5" specular="0.1" shininess="0.1"/>
    <texture name="floor" type="2d" builtin="checker" rgb1="0.45 0.45 0.48" rgb2="0.40 0.40 0.43" width="256" height="256"/>
    <material name="floor" texture="floor" texrepeat="8 8"/>
    <material name="wall" rgba="0.86 0.85 0.80 1"/>
    <material name="wood_dark" rgba="0.35 0.24 0.16 1"/>
    <material name="metal" rgba="0.55 0.56 0.58 1" specular="0.5"/>
"""


def scene_xml(object_names: tuple[str, ...], width: int = IMAGE_SIZE, height: int = IMAGE_SIZE, shadows: bool = False,
              appearances: tuple[int, ...] = ()) -> str:
    """Full MJCF text of the room, the robot and `object_names` (each in its appearance:
    `appearances[i]`, 0 where not given)."""
    parts = robot.robot_xml()
    specs = [objects_mod.get_object(n).appearance(k)
             for n, k in zip(object_names, tuple(appearances) + (0,) * (len(object_names) - len(appearances)))]
    bodies = "\n".join(objects_mod.object_body_xml(s) for s in specs)
    shadow = 4096 if shadows else 1
    return f"""<mujoco model="intentionsim">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{robot.TIMESTEP}" integrator="implicitfast" cone="elliptic" impratio="5"/>
  <size memory="20M"/>
  <visual>
    <global offwidth="{max(width, 64)}" offheight="{max(height, 64)}"/>
    <quality shadowsize="{shadow}" offsamples="0"/>
    <headlight ambient="0.35 0.35 0.35" diffuse="0.25 0.25 0.25"/>
  </visual>
  <default>
    {parts.defaults}
    <default class="object"><geom contype="1" conaffinity="1" friction="1 0.005 0.0001" solref="0.004 1" group="0"/></default>
    <default class="table"><geom contype="1" conaffinity="1" friction="0.8 0.005 0.0001"/></default>
  </default>
  <asset>
    {_ASSETS}
    {parts.assets}
  </asset>
  <worldbody>
    {_room_xml()}
{parts.body}
{bodies}
  </worldbody>
  <actuator>
    {parts.actuators}
  </actuator>
</mujoco>"""


def build_model(object_names: tuple[str, ...], width: int = IMAGE_SIZE, height: int = IMAGE_SIZE,
                shadows: bool = False, appearances: tuple[int, ...] = ()) -> mujoco.MjModel:
    """Compiled model (cached per object set, appearances, image size and user objects
    file); gravity compensation on."""
    return _build_model(tuple(object_names), width, height, shadows, tuple(appearances), objects_file())


@lru_cache(maxsize=24)
def _build_model(object_names: tuple[str, ...], width: int, height: int, shadows: bool,
                 appearances: tuple[int, ...], _objects: str | None) -> mujoco.MjModel:
    spec = mujoco.MjSpec.from_string(scene_xml(object_names, width, height, shadows, appearances))
    robot.enable_gravity_compensation(spec)
    model = spec.compile()
    if not shadows:
        for i in range(model.nlight):
            model.light_castshadow[i] = 0
    return model
