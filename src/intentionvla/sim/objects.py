"""The object catalog (objects.yaml) as typed specs, their MJCF bodies, and a
non-overlapping random table layout."""
from __future__ import annotations

from dataclasses import dataclass, replace
from functools import lru_cache
from importlib import resources

import numpy as np
import yaml

from intentionvla.sim.catalog_files import check_keys
from intentionvla.sim.rotations import euler_to_mat, euler_to_quat

from intentionvla.core.grammar import humanize

BODY_PREFIX = "obj/"
# "fixed": every object looks as its `geoms`; "varied": an object with other `appearances`
# (the hand) takes one at random per episode (training data of several people)
APPEARANCES = ("fixed", "varied")
_GEOM_TYPES = ("box", "cylinder", "capsule", "sphere", "ellipsoid")
MOVE_PHASES = ("reach", "carry")  # when a moving object moves: before the grasp / while the target is carried
SPLITS = ("", "test")  # "": any use; "test": the frozen test split only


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
    moves: tuple[str, ...] = ()  # the phases it moves in, once each (MOVE_PHASES); () = static
    appearances: tuple[tuple[dict, ...], ...] = ()  # other geom sets of the same object (appearance 1, 2, ...)
    kind: str = ""  # what sort of object it is (objects.yaml `kind`; default its own name)
    grounding: bool = False  # only for the localizer's grounding scenes (objects.yaml `grounding`)
    split: str = ""  # "test": an object of the frozen test split (objects.yaml `split`)

    @property
    def moving(self) -> bool:
        return bool(self.moves)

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


OBJECT_KEYS = ("description", "movable", "mass", "grasp", "yaw", "geoms", "surface", "container", "moving",
               "like", "kind", "grounding", "split", "appearances")
GEOM_KEYS = ("type", "size", "pos", "euler", "rgba")
_SIZE_LENGTH = {"box": 3, "ellipsoid": 3, "sphere": 1, "cylinder": 2, "capsule": 2}


def _numbers(where: str, key: str, value, length: int, positive: bool = False, unit: bool = False) -> list[float]:
    """`value` as `length` finite numbers (positive ones, or ones in [0, 1]) or a clear error."""
    ok = (isinstance(value, list) and len(value) == length
          and all(isinstance(v, int | float) and not isinstance(v, bool) and np.isfinite(v) for v in value))
    if ok and positive:
        ok = all(v > 0 for v in value)
    if ok and unit:
        ok = all(0 <= v <= 1 for v in value)
    if not ok:
        what = "positive " if positive else "in [0, 1] " if unit else ""
        raise ValueError(f"{where}: key '{key}' must be a list of {length} finite numbers {what}".rstrip()
                         + f", got {value!r}")
    return [float(v) for v in value]


def _number(where: str, key: str, value, positive: bool = False) -> float:
    return _numbers(where, key, [value] if not isinstance(value, list) else value, 1, positive)[0]


def _checked_geoms(where: str, geoms) -> list[dict]:
    if not geoms or not isinstance(geoms, list):
        raise ValueError(f"{where}: key 'geoms' must be a non-empty list of primitives, got {geoms!r}")
    for n, geom in enumerate(geoms):
        at = f"{where} geom {n}"
        check_keys(at, geom, GEOM_KEYS)
        if geom.get("type") not in _GEOM_TYPES:
            raise ValueError(f"{at}: key 'type' must be one of {list(_GEOM_TYPES)}, got {geom.get('type')!r}")
        for key in ("size", "pos", "rgba"):
            if key not in geom:
                raise ValueError(f"{at}: missing key '{key}'")
        _numbers(at, "size", geom["size"], _SIZE_LENGTH[geom["type"]], positive=True)
        _numbers(at, "pos", geom["pos"], 3)
        _numbers(at, "rgba", geom["rgba"], 4, unit=True)
        if "euler" in geom:
            _numbers(at, "euler", geom["euler"], 3)
    return geoms


def _check_places(where: str, raw: dict) -> None:
    surface, container = raw.get("surface"), raw.get("container")
    if surface is not None:
        if not isinstance(surface, dict) or set(surface) != {"center", "half", "top"}:
            raise ValueError(f"{where}: key 'surface' must be {{center: [x, y], half: [hx, hy], top: z}}, got {surface!r}")
        _numbers(where, "surface.center", surface["center"], 2)
        _numbers(where, "surface.half", surface["half"], 2, positive=True)
        _number(where, "surface.top", surface["top"])
    if container is not None:
        if not isinstance(container, dict) or set(container) != {"half", "floor", "rim"}:
            raise ValueError(f"{where}: key 'container' must be {{half: [hx, hy], floor: z, rim: z}}, "
                             f"got {container!r}")
        _numbers(where, "container.half", container["half"], 2, positive=True)
        if _number(where, "container.rim", container["rim"]) <= _number(where, "container.floor", container["floor"]):
            raise ValueError(f"{where}: key 'container.rim' must lie above 'container.floor', got {container!r}")


def _parse(name: str, raw: dict, catalog: dict, source: str = "objects.yaml") -> ObjectSpec:
    """One catalog entry (`catalog`: every raw entry, for `like:`), checked key by key;
    errors name `source`, the entry and the key."""
    where = f"{source}: object '{name}'"
    check_keys(where, raw, OBJECT_KEYS)
    if "like" in raw:
        if raw["like"] not in catalog or raw["like"] == name:
            raise ValueError(f"{where}: key 'like' names no other object: {raw['like']!r}")
        base = dict(catalog[raw["like"]])
        base.update({k: v for k, v in raw.items() if k != "like"})
        raw = base
    if "movable" not in raw or not isinstance(raw["movable"], bool):
        raise ValueError(f"{where}: key 'movable' must be true or false, got {raw.get('movable')!r}")
    geoms = _checked_geoms(where, raw.get("geoms"))
    appearances = tuple(tuple(_checked_geoms(f"{where} appearance {k + 1}", a.get("geoms") if isinstance(a, dict) else a))
                        for k, a in enumerate(raw.get("appearances") or ()))
    _check_places(where, raw)
    yaw = _numbers(where, "yaw", raw.get("yaw", [-np.pi, np.pi]), 2)
    if yaw[0] > yaw[1]:
        raise ValueError(f"{where}: key 'yaw' must be [low, high] with low <= high, got {yaw}")
    grasp = raw.get("grasp") or {}
    if not isinstance(grasp, dict) or set(grasp) - {"height", "width"}:
        raise ValueError(f"{where}: key 'grasp' must be {{height: m, width: m}}, got {grasp!r}")
    center, half = _bounding_box(geoms)
    return ObjectSpec(
        name=name, description=str(raw.get("description", name)), movable=raw["movable"],
        geoms=tuple(geoms), box_center=center, box_half=half, yaw_range=tuple(yaw),
        mass=_number(where, "mass", raw.get("mass", 0.1), positive=True),
        grasp_height=_number(where, "grasp.height", grasp.get("height", 0.0)),
        grasp_width=_number(where, "grasp.width", grasp.get("width", 0.0)),
        surface=raw.get("surface"), container=raw.get("container"), moves=_moves(where, raw.get("moving", False)),
        appearances=appearances, kind=str(raw.get("kind") or name), grounding=bool(raw.get("grounding", False)),
        split=_split(where, raw.get("split", "")),
    )


def _moves(where: str, value) -> tuple[str, ...]:
    """objects.yaml `moving`: true (one move before the grasp), false, or a list of phases."""
    if isinstance(value, bool):
        return ("reach",) if value else ()
    phases = tuple(value) if isinstance(value, list) else None
    if not phases or any(p not in MOVE_PHASES for p in phases) or len(set(phases)) != len(phases):
        raise ValueError(f"{where}: key 'moving' must be true, false or a list of distinct phases "
                         f"from {list(MOVE_PHASES)}, got {value!r}")
    return phases


def _split(where: str, value) -> str:
    if value not in SPLITS:
        raise ValueError(f"{where}: key 'split' must be 'test' or absent, got {value!r}")
    return value


def load_catalog() -> dict[str, ObjectSpec]:
    """All objects of objects.yaml, by name, with the run's user objects file merged over
    them (sim.catalog_files: `--objects FILE`)."""
    from intentionvla.sim.catalog_files import objects_file

    return _load_catalog(objects_file())


@lru_cache(maxsize=4)
def _load_catalog(user_file: str | None) -> dict[str, ObjectSpec]:
    from intentionvla.sim.catalog_files import merge_entries, read_catalog_file

    raw = yaml.safe_load(resources.files("intentionvla.sim").joinpath("objects.yaml").read_text())
    sources = dict.fromkeys(raw, "objects.yaml")
    if user_file is not None:
        user = read_catalog_file(user_file, "objects")
        raw = merge_entries(raw, user)
        sources.update(dict.fromkeys(user, user_file))
    catalog = {name: _parse(name, entry, raw, sources[name]) for name, entry in raw.items()}
    both = sorted(n for n, spec in catalog.items() if spec.grounding and spec.split == "test")
    if both:
        raise ValueError(f"objects {both} are both grounding objects and test-split objects")
    return catalog


def catalog_names() -> list[str]:
    """Every task object's name in words (core.grammar.humanize), sorted: what a simulator
    recording declares it can ask about (its object vocabulary). Grounding objects are left
    out (no task uses them), and so are the test split's (no training data may name them)."""
    return sorted({humanize(name) for name, spec in load_catalog().items()
                   if not spec.grounding and spec.split != "test"})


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
