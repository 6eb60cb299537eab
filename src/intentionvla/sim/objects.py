"""The object catalog (objects.yaml) as typed specs, their MJCF bodies, and a
non-overlapping random table layout."""
from __future__ import annotations

from dataclasses import dataclass, replace
from functools import lru_cache
from importlib import resources

import numpy as np
import yaml

from intentionvla.sim.rotations import euler_to_mat, euler_to_quat

from intentionvla.core.grammar import humanize

BODY_PREFIX = "obj/"
# "fixed": every object looks as its `geoms`; "varied": an object with other `appearances`
# (the hand) takes one at random per episode (training data of several people)
APPEARANCES = ("fixed", "varied")
_GEOM_TYPES = ("box", "cylinder", "capsule", "sphere", "ellipsoid")


@dataclass(frozen=True)
class ObjectSpec:
    name: str
    description: str
    movable: bool
    geoms: tuple[dict, ...]
    box_center: np.ndarray  # (3,) centre of the local bounding box
    box_half: np.ndarray  # (3,) half sizes of the local bounding box
    yaw_range: tuple[float, float]
    mass: float = 0.1
    grasp_height: float = 0.0
    grasp_width: float = 0.0
    surface: dict | None = None  # {"center": (2,), "half": (2,), "top": float}
    container: dict | None = None  # {"half": (2,), "floor": float, "rim": float}
    moving: bool = False
    appearances: tuple[tuple[dict, ...], ...] = ()  # other geom sets of the same object (appearance 1, 2, ...)
    kind: str = ""  # what sort of object it is (objects.yaml `kind`; default its own name)
    grounding: bool = False  # only for the localizer's grounding scenes (objects.yaml `grounding`)

    @property
    def body(self) -> str:
        return BODY_PREFIX + self.name

    @property
    def num_appearances(self) -> int:
        return 1 + len(self.appearances)

    def appearance(self, k: int) -> ObjectSpec:
        """The object with appearance k's geoms and their bounding box (0: itself); name,
        surface and container stay the object's."""
        if not 0 <= k < self.num_appearances:
            raise ValueError(f"object '{self.name}' has appearances 0..{self.num_appearances - 1}, got {k}")
        if k == 0:
            return self
        geoms = self.appearances[k - 1]
        center, half = _bounding_box(list(geoms))
        return replace(self, geoms=geoms, box_center=center, box_half=half)


def _geom_half_extent(geom: dict) -> np.ndarray:
    size = list(geom["size"])
    kind = geom["type"]
    if kind == "box" or kind == "ellipsoid":
        return np.array(size[:3], dtype=float)
    if kind == "sphere":
        return np.full(3, size[0])
    if kind == "cylinder":
        return np.array([size[0], size[0], size[1]])
    return np.array([size[0], size[0], size[1] + size[0]])  # capsule


def _bounding_box(geoms: list[dict]) -> tuple[np.ndarray, np.ndarray]:
    corners = []
    signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
    for geom in geoms:
        rot = euler_to_mat(np.array(geom.get("euler", (0, 0, 0)), dtype=float))
        corners.append(signs * _geom_half_extent(geom) @ rot.T + np.array(geom["pos"], dtype=float))
    pts = np.concatenate(corners)
    lo, hi = pts.min(0), pts.max(0)
    return (lo + hi) / 2, (hi - lo) / 2


def _parse(name: str, raw: dict, catalog: dict) -> ObjectSpec:
    if "like" in raw:
        base = dict(catalog[raw["like"]])
        base.update({k: v for k, v in raw.items() if k != "like"})
        raw = base
    geoms = _checked_geoms(name, raw.get("geoms"))
    appearances = tuple(tuple(_checked_geoms(f"{name}' appearance {k + 1} '", a.get("geoms")))
                        for k, a in enumerate(raw.get("appearances") or ()))
    center, half = _bounding_box(geoms)
    grasp = raw.get("grasp") or {}
    return ObjectSpec(
        name=name, description=raw.get("description", name), movable=bool(raw["movable"]),
        geoms=tuple(geoms), box_center=center, box_half=half,
        yaw_range=tuple(raw.get("yaw", (-np.pi, np.pi))), mass=float(raw.get("mass", 0.1)),
        grasp_height=float(grasp.get("height", 0.0)), grasp_width=float(grasp.get("width", 0.0)),
        surface=raw.get("surface"), container=raw.get("container"), moving=bool(raw.get("moving", False)),
        appearances=appearances, kind=str(raw.get("kind") or name), grounding=bool(raw.get("grounding", False)),
    )


def _checked_geoms(name: str, geoms: list[dict] | None) -> list[dict]:
    if not geoms:
        raise ValueError(f"object '{name}' has no geoms")
    for geom in geoms:
        if geom.get("type") not in _GEOM_TYPES:
            raise ValueError(f"object '{name}': geom type must be one of {_GEOM_TYPES}, got {geom.get('type')!r}")
    return geoms


@lru_cache(maxsize=1)
def load_catalog() -> dict[str, ObjectSpec]:
    """All objects of objects.yaml, by name."""
    raw = yaml.safe_load(resources.files("intentionvla.sim").joinpath("objects.yaml").read_text())
    return {name: _parse(name, entry, raw) for name, entry in raw.items()}


def catalog_names() -> list[str]:
    """Every task object's name in words (core.grammar.humanize), sorted: what a simulator
    recording declares it can ask about (its object vocabulary). Grounding objects are left
    out: no task uses them."""
    return sorted({humanize(name) for name, spec in load_catalog().items() if not spec.grounding})


def spec_of(name: str) -> ObjectSpec:
    """A catalog object by its name or its name in words ("glue stick")."""
    catalog = load_catalog()
    spec = catalog.get(name) or {humanize(n): s for n, s in catalog.items()}.get(name)
    if spec is None:
        raise ValueError(f"unknown object {name!r}; known objects: {', '.join(sorted(catalog))}")
    return spec


def kind_name(name: str) -> str:
    """An object's kind in words (a catalog name or its words -> the kind's words): what
    the object_poses head is told to find ("real hand" -> "hand", "plate white" -> "plate")."""
    return humanize(spec_of(name).kind)


def get_object(name: str) -> ObjectSpec:
    catalog = load_catalog()
    if name not in catalog:
        raise ValueError(f"unknown object '{name}'; known objects: {', '.join(sorted(catalog))}")
    return catalog[name]


def _fmt(v) -> str:
    return " ".join(f"{float(x):.9g}" for x in np.ravel(v))


def object_body_xml(spec: ObjectSpec) -> str:
    """MJCF body of one object (free joint if movable, mocap body otherwise)."""
    lines = [f'<body name="{spec.body}"' + ("" if spec.movable else ' mocap="true"') + ' pos="0 0 -1">']
    if spec.movable:
        lines.append(f'  <freejoint name="{spec.body}"/>')
    for i, geom in enumerate(spec.geoms):
        quat = euler_to_quat(np.array(geom.get("euler", (0, 0, 0)), dtype=float))
        round_ = geom["type"] in ("cylinder", "capsule")
        attrs = (f'name="{spec.body}/{i}" type="{geom["type"]}" size="{_fmt(geom["size"])}" '
                 f'pos="{_fmt(geom["pos"])}" quat="{_fmt(quat)}" rgba="{_fmt(geom["rgba"])}" class="object"')
        if round_ and spec.movable:  # rolling friction keeps pens from rolling away
            attrs += ' condim="6" friction="1 0.01 0.002"'
        lines.append(f"  <geom {attrs}/>")
    if spec.movable:  # exact mass, the geoms only give the shape
        lines.append(f'  <inertial pos="{_fmt(spec.box_center)}" mass="{spec.mass}" '
                     f'diaginertia="{_fmt(_box_inertia(spec.mass, spec.box_half))}"/>')
    lines.append("</body>")
    return "\n".join(lines)


def _box_inertia(mass: float, half: np.ndarray) -> np.ndarray:
    x, y, z = 2 * half
    return mass / 12 * np.array([y * y + z * z, x * x + z * z, x * x + y * y])


# -- layout ---------------------------------------------------------------------------
def footprint_corners(spec: ObjectSpec, x: float, y: float, yaw: float, margin: float = 0.0) -> np.ndarray:
    """(4, 2) world corners of the object's bounding box at pose (x, y, yaw)."""
    c, s = np.cos(yaw), np.sin(yaw)
    rot = np.array([[c, -s], [s, c]])
    hx, hy = spec.box_half[:2] + margin
    local = np.array([[-hx, -hy], [hx, -hy], [hx, hy], [-hx, hy]]) + spec.box_center[:2]
    return local @ rot.T + (x, y)


def polygons_overlap(a: np.ndarray, b: np.ndarray) -> bool:
    """Separating-axis test for two convex polygons (N, 2)."""
    if np.any(a.max(0) < b.min(0)) or np.any(b.max(0) < a.min(0)):  # bounding boxes apart
        return False
    for poly in (a, b):
        edges = np.roll(poly, -1, axis=0) - poly
        for nx, ny in np.stack([-edges[:, 1], edges[:, 0]], axis=1):
            pa, pb = a @ (nx, ny), b @ (nx, ny)
            if pa.max() < pb.min() or pb.max() < pa.min():
                return False
    return True


@dataclass(frozen=True)
class LayoutBounds:
    """Where footprint centres may go (the task's two objects: reachable; distractors: a
    wider area, all in the front camera's view) and what must stay on the table."""

    center_x: tuple[float, float] = (0.17, 0.41)
    center_y: tuple[float, float] = (-0.28, 0.28)
    distractor_x: tuple[float, float] = (0.15, 0.5)
    distractor_y: tuple[float, float] = (-0.3, 0.3)
    distractor_max_radius: float = 0.55
    table_x: tuple[float, float] = (0.08, 0.72)
    table_y: tuple[float, float] = (-0.5, 0.5)
    max_radius: float = 0.41  # from the robot base: top-down reach at carry height
    min_radius: float = 0.17
    margin: float = 0.025  # free space kept around each object (m)


def _centre_region(bounds: LayoutBounds, reach: bool) -> tuple[tuple, tuple, float]:
    if reach:
        return bounds.center_x, bounds.center_y, bounds.max_radius
    return bounds.distractor_x, bounds.distractor_y, bounds.distractor_max_radius


def pose_fits(spec: ObjectSpec, pose: tuple[float, float, float], bounds: LayoutBounds,
              placed: list[np.ndarray], reach: bool = True) -> bool:
    """Is (x, y, yaw) in its region (reachable if `reach`), on the table and clear of the
    `placed` footprints?"""
    x, y, yaw = pose
    (x0, x1), (y0, y1), max_radius = _centre_region(bounds, reach)
    if not (x0 <= x <= x1 and y0 <= y <= y1 and bounds.min_radius <= np.hypot(x, y) <= max_radius):
        return False
    corners = footprint_corners(spec, x, y, yaw, bounds.margin)
    if (corners[:, 0].min() < bounds.table_x[0] or corners[:, 0].max() > bounds.table_x[1]
            or corners[:, 1].min() < bounds.table_y[0] or corners[:, 1].max() > bounds.table_y[1]):
        return False
    return not any(polygons_overlap(corners, other) for other in placed)


def sample_pose(spec: ObjectSpec, rng: np.random.Generator, bounds: LayoutBounds,
                placed: list[np.ndarray], reach: bool = True, tries: int = 200) -> tuple[float, float, float] | None:
    """One (x, y, yaw) that keeps `spec` clear of the `placed` footprints, or None."""
    xs, ys, _ = _centre_region(bounds, reach)
    for _ in range(tries):
        pose = (float(rng.uniform(*xs)), float(rng.uniform(*ys)), float(rng.uniform(*spec.yaw_range)))
        if pose_fits(spec, pose, bounds, placed, reach):
            return pose
    return None


def sample_layout(specs: list[ObjectSpec], rng: np.random.Generator, bounds: LayoutBounds = LayoutBounds(),
                  num_reachable: int | None = None, attempts: int = 100) -> list[tuple[float, float, float]]:
    """Non-overlapping (x, y, yaw) for every spec, deterministic in `rng`. The first
    `num_reachable` specs (default: all) must be in reach; the rest are distractors.
    The task's objects are placed first, then the rest, largest first."""
    num_reachable = len(specs) if num_reachable is None else num_reachable
    by_size = lambda i: -float(np.prod(specs[i].box_half[:2]))
    order = sorted(range(num_reachable), key=by_size) + sorted(range(num_reachable, len(specs)), key=by_size)
    for _ in range(attempts):
        poses: dict[int, tuple[float, float, float]] = {}
        placed: list[np.ndarray] = []
        for i in order:
            pose = sample_pose(specs[i], rng, bounds, placed, reach=i < num_reachable)
            if pose is None:
                break
            poses[i] = pose
            placed.append(footprint_corners(specs[i], *pose, bounds.margin))
        else:
            return [poses[i] for i in range(len(specs))]
    raise ValueError(f"could not place objects {[s.name for s in specs]} without overlap")
