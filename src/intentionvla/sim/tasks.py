"""The task registry (tasks.yaml): tasks, their instructions and the evaluation suites.

`train` holds only in-distribution tasks with their direct and training intention
instructions; unseen and test instructions are checked at load time never to appear in
it. Suites marked `split: test` form the frozen test split (docs/evaluation.md): their
tasks' groups end in `_test`, only they use the catalog's test objects, and no
recording is made of them."""
from __future__ import annotations

import json
from dataclasses import dataclass
from functools import lru_cache
from importlib import resources
from pathlib import Path

import yaml

from intentionvla.sim.catalog_files import check_keys, merge_entries, objects_file, read_catalog_file, tasks_file
from intentionvla.sim.objects import load_catalog

INSTRUCTION_KINDS = ("direct", "intention", "unseen", "test")
RELATIONS = ("on", "in")
SPLITS = ("dev", "test")
TEST_GROUP_SUFFIX = "_test"  # task groups of the test split (novel_test, hri_static_test, ...)


@dataclass(frozen=True)
class Task:
    task_id: str
    group: str  # in_distribution | novel | hri | *_test (the test split's)
    target: str  # object to pick
    placement: str  # object to put it on / in
    relation: str  # "on" | "in"
    distractors: tuple[str, ...]
    time_limit: int  # control steps
    direct: str
    intention: tuple[str, ...]
    unseen: tuple[str, ...]
    test: tuple[str, ...] = ()  # held-out instructions of the frozen test split

    @property
    def is_test(self) -> bool:
        return self.group.endswith(TEST_GROUP_SUFFIX)

    def instructions(self, kind: str) -> tuple[str, ...]:
        if kind not in INSTRUCTION_KINDS:
            raise ValueError(f"unknown instruction kind '{kind}'; valid: {', '.join(INSTRUCTION_KINDS)}")
        return (self.direct,) if kind == "direct" else getattr(self, kind)

    def kind_of(self, instruction: str) -> str | None:
        """Which pool of this task holds `instruction` (None if none)."""
        for kind in INSTRUCTION_KINDS:
            if instruction in self.instructions(kind):
                return kind
        return None


@dataclass(frozen=True)
class SuiteEntry:
    task_id: str
    instruction: str
    instruction_kind: str  # direct | intention | unseen


TASK_KEYS = ("group", "target", "placement", "relation", "distractors", "time_limit", "direct", "intention",
             "unseen", "test")
SUITE_KEYS = ("groups", "tasks", "kinds", "suites", "split")
_REQUIRED = ("group", "target", "placement", "relation", "distractors", "time_limit", "direct")


def _strings(where: str, key: str, value) -> tuple[str, ...]:
    if not isinstance(value, list) or not all(isinstance(v, str) and v.strip() for v in value):
        raise ValueError(f"{where}: key '{key}' must be a list of non-empty strings, got {value!r}")
    return tuple(value)


def _task(task_id: str, raw: dict, source: str = "tasks.yaml") -> Task:
    """One registry entry, checked key by key; errors name `source`, the task and the key."""
    where = f"{source}: task '{task_id}'"
    check_keys(where, raw, TASK_KEYS)
    missing = [k for k in _REQUIRED if k not in raw]
    if missing:
        raise ValueError(f"{where}: missing key '{missing[0]}'")
    limit = raw["time_limit"]
    if not isinstance(limit, int) or isinstance(limit, bool) or limit < 1:
        raise ValueError(f"{where}: key 'time_limit' must be a positive whole number of control steps, got {limit!r}")
    for key in ("group", "target", "placement", "direct"):
        if not isinstance(raw[key], str) or not raw[key].strip():
            raise ValueError(f"{where}: key '{key}' must be a non-empty string, got {raw[key]!r}")
    task = Task(
        task_id=task_id, group=raw["group"], target=raw["target"], placement=raw["placement"],
        relation=str(raw["relation"]), distractors=_strings(where, "distractors", raw["distractors"]),
        time_limit=limit, direct=raw["direct"],
        intention=_strings(where, "intention", raw.get("intention", [])),
        unseen=_strings(where, "unseen", raw.get("unseen", [])), test=_strings(where, "test", raw.get("test", [])),
    )
    if task.relation not in RELATIONS:
        raise ValueError(f"{where}: key 'relation' must be one of {list(RELATIONS)}, got '{task.relation}'")
    catalog = load_catalog()
    for key, names in (("target", [task.target]), ("placement", [task.placement]), ("distractors", task.distractors)):
        for name in names:
            if name not in catalog:
                raise ValueError(f"{where}: key '{key}' names an unknown object '{name}'; known objects: "
                                 f"{', '.join(sorted(catalog))}")
    place = catalog[task.placement]
    if task.relation == "on" and place.surface is None:
        raise ValueError(f"{where}: key 'placement': '{task.placement}' has no surface for relation 'on'")
    if task.relation == "in" and place.container is None:
        raise ValueError(f"{where}: key 'placement': '{task.placement}' is no container for relation 'in'")
    if not catalog[task.target].movable:
        raise ValueError(f"{where}: key 'target': '{task.target}' is not movable")
    if len(task.distractors) < 3:
        raise ValueError(f"{where}: key 'distractors' needs at least 3 objects, has {len(task.distractors)}")
    if task.target in task.distractors or task.placement in task.distractors:
        raise ValueError(f"{where}: key 'distractors' must not hold the target or the placement")
    test_objects = [n for n in (task.target, task.placement, *task.distractors) if catalog[n].split == "test"]
    if test_objects and not task.is_test:
        raise ValueError(f"{where}: uses test-split objects {test_objects} in group {task.group}; "
                         f"only groups ending in '{TEST_GROUP_SUFFIX}' may")
    return task


def _registry() -> tuple[dict[str, Task], dict[str, dict]]:
    return _load_registry(tasks_file(), objects_file())


@lru_cache(maxsize=4)
def _load_registry(user_file: str | None, _objects: str | None) -> tuple[dict[str, Task], dict[str, dict]]:
    """The packaged registry with the run's user tasks file merged over it (`_objects`: the
    objects file in use, part of the cache key since tasks are checked against it)."""
    raw = yaml.safe_load(resources.files("intentionvla.sim").joinpath("tasks.yaml").read_text())
    raw_tasks, suites = raw["tasks"], dict(raw["suites"])
    sources = dict.fromkeys(raw_tasks, "tasks.yaml")
    user_suites: dict = {}
    if user_file is not None:
        user = read_catalog_file(user_file, "tasks")
        unknown = sorted(set(user) - {"tasks", "suites"})
        if unknown or not isinstance(user.get("tasks", {}), dict) or not isinstance(user.get("suites", {}), dict):
            raise ValueError(f"{user_file}: must hold `tasks: {{id: {{keys}}}}` and optionally "
                             f"`suites: {{name: {{keys}}}}`" + (f"; unknown key '{unknown[0]}'" if unknown else ""))
        new_ids = [t for t in user.get("tasks", {}) if t not in raw_tasks]
        raw_tasks = merge_entries(raw_tasks, user.get("tasks", {}))
        user_suites = user.get("suites", {})
        suites = merge_entries(suites, user_suites)
        sources.update(dict.fromkeys(user.get("tasks", {}), user_file))
        named = {t for spec in suites.values() if isinstance(spec, dict) for t in spec.get("tasks", ())}
        grouped = {g for spec in suites.values() if isinstance(spec, dict) for g in spec.get("groups", ())}
        for tid in new_ids:
            entry = raw_tasks[tid]
            if tid in named or tid in suites:
                continue
            if isinstance(entry, dict) and entry.get("group") not in grouped:
                kinds = [k for k in INSTRUCTION_KINDS if k == "direct" or entry.get(k)]
                suites[tid] = {"tasks": [tid], "kinds": kinds}
    tasks = {tid: _task(tid, entry, sources[tid]) for tid, entry in raw_tasks.items()}
    for name, spec in suites.items():
        where = f"{user_file if name in user_suites else 'tasks.yaml'}: suite '{name}'"
        check_keys(where, spec, SUITE_KEYS)
        for t in spec.get("tasks", ()):
            if t not in tasks:
                raise ValueError(f"{where}: key 'tasks' names an unknown task '{t}'")
        for k in spec.get("kinds", ()):
            if k not in INSTRUCTION_KINDS:
                raise ValueError(f"{where}: key 'kinds' must hold kinds from {list(INSTRUCTION_KINDS)}, got '{k}'")
    trained = {i for t in tasks.values() if t.group == "in_distribution" for i in (t.direct, *t.intention)}
    leaked = sorted({i for t in tasks.values() for i in t.unseen} & trained)
    if leaked:
        raise ValueError(f"unseen instructions also appear in training pools: {leaked}")
    held_out = {i for t in tasks.values() for i in t.test}
    leaked = sorted(held_out & (trained | {i for t in tasks.values() for i in t.unseen}))
    if leaked:
        raise ValueError(f"test instructions also appear in training or dev pools: {leaked}")
    for name, spec in suites.items():
        split = spec.get("split", "dev")
        if split not in SPLITS:
            raise ValueError(f"suite '{name}': split must be one of {SPLITS}, got {split!r}")
        members = [t for t in tasks.values() if t.task_id in spec.get("tasks", ()) or t.group in spec.get("groups", ())]
        if split == "dev" and any(t.is_test for t in members):
            raise ValueError(f"suite '{name}' is not marked `split: test` but holds test-split tasks "
                             f"{[t.task_id for t in members if t.is_test]}")
    return tasks, suites


def list_tasks() -> list[str]:
    return list(_registry()[0])


def list_suites() -> list[str]:
    return list(_registry()[1])


def suite_split(name: str) -> str:
    """"test" for a suite of the frozen test split, else "dev"."""
    suites = _registry()[1]
    if name not in suites:
        raise ValueError(f"unknown suite '{name}'; valid suites: {', '.join(suites)}")
    return suites[name].get("split", "dev")


def get_task(task_id: str) -> Task:
    tasks = _registry()[0]
    if task_id not in tasks:
        raise ValueError(f"unknown task '{task_id}'; valid tasks: {', '.join(tasks)}")
    return tasks[task_id]


def suite_tasks(name: str) -> list[str]:
    """Task ids of a suite, in registry order."""
    tasks, suites = _registry()
    if name not in suites:
        raise ValueError(f"unknown suite '{name}'; valid suites: {', '.join(suites)}")
    spec = suites[name]
    if "suites" in spec:
        ids = {t for sub in spec["suites"] for t in suite_tasks(sub)}
    else:
        ids = set(spec.get("tasks", ())) | {t for t, task in tasks.items() if task.group in spec.get("groups", ())}
    return [t for t in tasks if t in ids]


def get_suite(name: str, instructions: dict[str, list[str]] | None = None) -> list[SuiteEntry]:
    """Entries (task, instruction, kind) of suite `name`. `instructions` (task id -> list,
    e.g. from `load_instruction_file`) replaces the suite's instructions for those tasks;
    they carry the suite's main kind (its last listed kind)."""
    tasks, suites = _registry()
    member_ids = suite_tasks(name)
    spec = suites[name]
    if "suites" in spec:
        entries = [e for sub in spec["suites"] for e in get_suite(sub)]
        kinds = ["unseen"]
    else:
        kinds = spec["kinds"]
        entries = [SuiteEntry(t, i, k) for t in member_ids for k in kinds for i in tasks[t].instructions(k)]
    if instructions:
        outside = sorted(set(instructions) - set(member_ids))
        if outside:
            raise ValueError(f"instruction file names tasks {outside} that are not in suite '{name}' "
                             f"(its tasks: {', '.join(member_ids)})")
        entries = [e for e in entries if e.task_id not in instructions]
        entries += [SuiteEntry(t, i, kinds[-1]) for t, items in instructions.items() for i in items]
        order = {t: n for n, t in enumerate(member_ids)}
        entries.sort(key=lambda e: order[e.task_id])
    return entries


def load_instruction_file(path: str | Path) -> dict[str, list[str]]:
    """Read a YAML or JSON file {task_id: [instruction, ...]} and validate it."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"instruction file not found: {path}")
    text = path.read_text()
    try:
        data = json.loads(text) if path.suffix.lower() == ".json" else yaml.safe_load(text)
    except (json.JSONDecodeError, yaml.YAMLError) as exc:
        raise ValueError(f"instruction file {path} is not valid {path.suffix or 'YAML'}: {exc}") from None
    if not isinstance(data, dict) or not data:
        raise ValueError(f"instruction file {path} must map task ids to lists of instructions, "
                         f"got {type(data).__name__}")
    known = list_tasks()
    out: dict[str, list[str]] = {}
    for task_id, items in data.items():
        if task_id not in known:
            raise ValueError(f"instruction file {path}: unknown task '{task_id}'; valid tasks: {', '.join(known)}")
        if not isinstance(items, list) or not items:
            raise ValueError(f"instruction file {path}: task '{task_id}' must have a non-empty list of "
                             f"instructions, got {type(items).__name__}")
        for n, item in enumerate(items):
            if not isinstance(item, str) or not item.strip():
                raise ValueError(f"instruction file {path}: task '{task_id}' item {n} must be a "
                                 f"non-empty string, got {item!r}")
        out[task_id] = [item.strip() for item in items]
    return out


GROUNDING_DISTRACTORS = 3


def grounding_task(index: int, rng) -> Task:
    """A grounding scene outside the registry (group "grounding"): a random in-distribution
    target put on / into a random grounding object (objects.yaml `grounding`), among
    GROUNDING_DISTRACTORS distractors of kinds other than the pair's and each other's, so
    that every kind in the scene is one object. The scripted expert performs it; its frames
    teach the object_poses localizer to find a kind in looks no task uses
    (eval.pose_frames.collect_grounding_frames). Its direct instruction names both objects;
    its one intention instruction is a training intention instruction for the same target
    followed by where it goes ("... It goes on the white plate."), so that a namer learns that
    a place the instruction names overrides the training tasks' hand. `rng`: a numpy Generator."""
    from intentionvla.core.grammar import humanize
    from intentionvla.sim.objects import load_catalog

    catalog = load_catalog()
    tasks = [t for t in _registry()[0].values() if t.group == "in_distribution"]
    targets = sorted({t.target for t in tasks})
    places = sorted(n for n, spec in catalog.items() if spec.grounding)
    if not places:
        raise ValueError("objects.yaml has no grounding objects (`grounding: true`)")
    target, placement = targets[rng.integers(len(targets))], places[rng.integers(len(places))]
    kinds = {catalog[target].kind, catalog[placement].kind}
    pool = sorted({n for t in tasks for n in (t.target, t.placement, *t.distractors)} | set(places))
    distractors: list[str] = []
    for name in rng.permutation(pool):
        if catalog[name].kind not in kinds:
            distractors.append(str(name))
            kinds.add(catalog[name].kind)
        if len(distractors) == GROUNDING_DISTRACTORS:
            break
    relation = "in" if catalog[placement].container else "on"
    where = f"{relation} the {catalog[placement].description}"
    reasons = [i for t in tasks if t.target == target for i in t.intention]
    intention = (f"{reasons[rng.integers(len(reasons))]} It goes {where}.",) if reasons else ()
    return Task(f"grounding_{index}", "grounding", target, placement, relation, tuple(distractors),
                max(t.time_limit for t in tasks), f"Put the {humanize(target)} {where}.", intention, ())
