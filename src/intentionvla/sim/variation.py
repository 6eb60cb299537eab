"""Scene variation for evaluation (`intentionvla eval --randomize lighting,texture,camera`):
per trial, drawn from the trial's seed alone (a stream apart from the layout's, so a trial
shows the same objects in the same places with and without it), applied to the compiled
model before the episode starts and recorded with the trial.

- lighting: each light's direction turned by up to LIGHT_TURN_RAD, its diffuse intensity
  scaled by LIGHT_SCALE;
- texture: the desk takes one of TABLE_MATERIALS, tinted by a colour drawn in TABLE_TINT;
- camera: the front camera moved by up to CAMERA_SHIFT_M and turned by up to
  CAMERA_TURN_DEG (the episode's camera calibration follows).
"""
from __future__ import annotations

from collections.abc import Sequence

import mujoco
import numpy as np

from intentionvla.core.schema import CAMERA

FACTORS = ("lighting", "texture", "camera")
VARIATION_STREAM = 0x7661  # the draw's seed word, apart from the layout's and the appearances'
LIGHT_TURN_RAD = 0.45
LIGHT_SCALE = (0.6, 1.4)
TABLE_MATERIALS = ("desk", "desk_laminate", "desk_grain")  # sim.scene's desk materials
TABLE_TINT = (0.65, 1.0)  # per channel
CAMERA_SHIFT_M = 0.01
CAMERA_TURN_DEG = 2.0
_TABLE_GEOM = "table"


def parse_factors(value: str | Sequence[str] | None) -> tuple[str, ...]:
    """'lighting,camera' or a list -> validated factors in FACTORS order (unknown ones raise)."""
    if value is None:
        return ()
    names = [v.strip() for v in (value.split(",") if isinstance(value, str) else value)]
    names = [n for n in names if n]
    unknown = [n for n in names if n not in FACTORS]
    if unknown:
        raise ValueError(f"unknown --randomize factor(s) {unknown}; choose from {', '.join(FACTORS)}")
    return tuple(f for f in FACTORS if f in names)


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)


def _turn(direction: np.ndarray, rng: np.random.Generator, max_angle: float) -> np.ndarray:
    """`direction` turned by an angle up to `max_angle` about a random perpendicular axis."""
    axis = _unit(np.cross(direction, rng.normal(size=3)))
    angle = rng.uniform(0.0, max_angle)
    quat = np.zeros(4)
    mujoco.mju_axisAngle2Quat(quat, axis, angle)
    out = np.zeros(3)
    mujoco.mju_rotVecQuat(out, direction, quat)
    return out


def draw(factors: Sequence[str], seed: int, model: mujoco.MjModel) -> dict[str, list[float] | str]:
    """The variation of one trial: what `apply` sets, as JSON-ready values."""
    rng = np.random.default_rng([int(seed), VARIATION_STREAM])
    out: dict[str, list[float] | str] = {}
    if "lighting" in factors:
        out["light_dir"] = [round(float(x), 6) for d in model.light_dir
                            for x in _unit(_turn(_unit(np.array(d, dtype=np.float64)), rng, LIGHT_TURN_RAD))]
        out["light_scale"] = [round(float(rng.uniform(*LIGHT_SCALE)), 6) for _ in model.light_dir]
    if "texture" in factors:
        out["table_material"] = TABLE_MATERIALS[int(rng.integers(len(TABLE_MATERIALS)))]
        out["table_tint"] = [round(float(x), 6) for x in rng.uniform(*TABLE_TINT, size=3)]
    if "camera" in factors:
        shift = _unit(rng.normal(size=3)) * rng.uniform(0.0, CAMERA_SHIFT_M)
        out["camera_shift_m"] = [round(float(x), 6) for x in shift]
        out["camera_turn"] = [round(float(x), 6) for x in
                              (*_unit(rng.normal(size=3)), np.deg2rad(rng.uniform(0.0, CAMERA_TURN_DEG)))]
    return out


def apply(model: mujoco.MjModel, variation: dict) -> None:
    """Set `variation` on a freshly compiled model (in place; the env varies its own copy
    of the cached model, so every trial starts from the compiled scene)."""
    cam, table = model.camera(CAMERA).id, model.geom(_TABLE_GEOM).id
    if "light_dir" in variation:
        model.light_dir[:] = np.reshape(variation["light_dir"], (-1, 3))
        model.light_diffuse[:] = model.light_diffuse * np.asarray(variation["light_scale"])[:, None]
    if "table_material" in variation:
        mat = model.material(variation["table_material"]).id
        model.geom_matid[table] = mat
        model.mat_rgba[mat, :3] = model.mat_rgba[mat, :3] * np.asarray(variation["table_tint"])
    if "camera_shift_m" in variation:
        model.cam_pos[cam] = model.cam_pos[cam] + np.asarray(variation["camera_shift_m"])
        *axis, angle = variation["camera_turn"]
        turn, quat = np.zeros(4), np.zeros(4)
        mujoco.mju_axisAngle2Quat(turn, np.asarray(axis, dtype=np.float64), float(angle))
        mujoco.mju_mulQuat(quat, turn, model.cam_quat[cam].copy())  # a turn in the world frame
        model.cam_quat[cam] = quat
