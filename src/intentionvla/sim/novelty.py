"""How far an object's geometry is from another's: the checks that keep the frozen test
split's objects and hands novel (tests/sim/test_splits.py runs them on the catalog).

- `layout_distance(a, b)`: two primitive layouts, each normalized for position and scale
  (its bounding box's centre and largest half size), compared part by part (a Hausdorff
  distance over the parts' centres and extents; parts of another shape family cost
  `FAMILY_GAP` more; details smaller than `DETAIL` of the object's size are not parts);
  0 for a recoloured, moved or uniformly scaled copy. `NEAR_COPY` is the distance under
  which a layout counts as a copy of another.
- `near_parts(test, train)`: the parts (each geom: a palm, a finger, a forearm) of a test
  hand that lie within `PART_DISTANCE_M` and `PART_ANGLE_RAD` of a part of a training look,
  in the object's own frame.
"""
from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from intentionvla.sim.objects import ObjectSpec, _bounding_box, _geom_half_extent
from intentionvla.sim.rotations import euler_to_mat

NEAR_COPY = 0.08  # layout distance (fraction of the object's size) under which it is a copy
FAMILY_GAP = 0.05  # extra distance between parts of different shape families
DETAIL = 0.15  # parts whose normalized extent is smaller than this are details
PART_DISTANCE_M = 0.005
PART_ANGLE_RAD = 0.2
# primitives that look alike from a camera are compared with each other
_SHAPE_FAMILY = {"box": "box", "cylinder": "round", "capsule": "round", "sphere": "blob", "ellipsoid": "blob"}


def looks(spec: ObjectSpec) -> list[tuple[dict, ...]]:
    """Every geom set the object can show (appearance 0 and its other appearances)."""
    return [spec.appearance(k).geoms for k in range(spec.num_appearances)]


def _descriptors(geoms: Sequence[dict]) -> list[tuple[str, np.ndarray]]:
    """(family, (6,) [centre, axis-aligned half extent] normalized by the layout's size)."""
    center, half = _bounding_box(list(geoms))
    scale = float(half.max())
    out = []
    for geom in geoms:
        rot = euler_to_mat(np.array(geom.get("euler", (0, 0, 0)), dtype=float))
        extent = np.abs(rot) @ _geom_half_extent(geom)
        pos = np.array(geom["pos"], dtype=float)
        out.append((_SHAPE_FAMILY[geom["type"]], np.concatenate([(pos - center) / scale, extent / scale])))
    return out


def _one_way(a: list, b: list) -> float:
    """The farthest part of `a` from its nearest part of `b`."""
    worst = 0.0
    for family, d in a:
        if np.linalg.norm(d[3:]) < DETAIL:
            continue
        nearest = min(float(np.linalg.norm(d - e)) + (0.0 if f == family else FAMILY_GAP) for f, e in b)
        worst = max(worst, nearest)
    return worst


def layout_distance(a: Sequence[dict], b: Sequence[dict]) -> float:
    """Hausdorff distance between two normalized primitive layouts (0: the same shape)."""
    da, db = _descriptors(a), _descriptors(b)
    return max(_one_way(da, db), _one_way(db, da))


def _axes(geom: dict) -> np.ndarray:
    return euler_to_mat(np.array(geom.get("euler", (0, 0, 0)), dtype=float))


def _part_angle(a: dict, b: dict) -> float:
    """Angle between two parts' orientations: a round part's axis (as a line), a box's or
    blob's heading (its x axis, as a line)."""
    col = 2 if _SHAPE_FAMILY[a["type"]] == "round" else 0
    cos = abs(float(_axes(a)[:, col] @ _axes(b)[:, col]))
    return float(np.arccos(np.clip(cos, -1.0, 1.0)))


def near_parts(test: Sequence[dict], train: Sequence[dict]) -> list[tuple[int, int]]:
    """(test geom index, train geom index) of every test part within PART_DISTANCE_M and
    PART_ANGLE_RAD of a train part of the same shape family."""
    pairs = []
    for i, a in enumerate(test):
        for j, b in enumerate(train):
            if _SHAPE_FAMILY[a["type"]] != _SHAPE_FAMILY[b["type"]]:
                continue
            gap = float(np.linalg.norm(np.subtract(a["pos"], b["pos"], dtype=float)))
            if gap < PART_DISTANCE_M and _part_angle(a, b) < PART_ANGLE_RAD:
                pairs.append((i, j))
    return pairs
