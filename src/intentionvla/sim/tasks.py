"""The task registry (tasks.yaml): tasks, their instructions and the evaluation suites.

`train` holds only in-distribution tasks with their direct and training intention
instructions; unseen instructions are checked at load time never to appear in it."""
from __future__ import annotations

import json
from dataclasses import dataclass
from functools import lru_cache
from importlib import resources
from pathlib import Path

import yaml

from intentionvla.sim.objects import get_object

INSTRUCTION_KINDS = ("direct", "intention", "unseen")
RELATIONS = ("on", "in")


@dataclass(frozen=True)
class Task:
    task_id: str
    group: str  # in_distribution | novel | hri
    target: str  # object to pick
    placement: str  # object to put it on / in
    relation: str  # "on" | "in"
    distractors: tuple[str, ...]
    time_limit: int  # control steps
    direct: str
    intention: tuple[str, ...]
    unseen: tuple[str, ...]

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


def _task(task_id: str, raw: dict) -> Task:
    task = Task(
        task_id=task_id, group=raw["group"], target=raw["target"], placement=raw["placement"],
        relation=str(raw["relation"]), distractors=tuple(raw["distractors"]),
        time_limit=int(raw["time_limit"]), direct=raw["direct"],
        intention=tuple(raw.get("intention", ())), unseen=tuple(raw.get("unseen", ())),
    )
    if task.relation not in RELATIONS:
        raise ValueError(f"task '{task_id}': relation must be one of {RELATIONS}, got '{task.relation}'")
    for name in (task.target, task.placement, *task.distractors):
        get_object(name)  # raises on unknown objects
    if len(task.distractors) < 3:
        raise ValueError(f"task '{task_id}' needs at least 3 distractors, has {len(task.distractors)}")
    if task.target in task.distractors or task.placement in task.distractors:
        raise ValueError(f"task '{task_id}': target/placement must not be distractors")
    return task


@lru_cache(maxsize=1)
def _registry() -> tuple[dict[str, Task], dict[str, dict]]:
    raw = yaml.safe_load(resources.files("intentionvla.sim").joinpath("tasks.yaml").read_text())
    tasks = {tid: _task(tid, entry) for tid, entry in raw["tasks"].items()}
    suites = raw["suites"]
    trained = {i for t in tasks.values() if t.group == "in_distribution" for i in (t.direct, *t.intention)}
    leaked = sorted({i for t in tasks.values() for i in t.unseen} & trained)
    if leaked:
        raise ValueError(f"unseen instructions also appear in training pools: {leaked}")
    return tasks, suites


def list_tasks() -> list[str]:
    return list(_registry()[0])


def list_suites() -> list[str]:
    return list(_registry()[1])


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
