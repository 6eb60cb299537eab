"""`intentionvla sim ...`: list tasks, evaluate the scripted expert, render a video,
record a LeRobot dataset, and run a closed-loop rollout against a policy server."""
from __future__ import annotations

import contextlib
import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Literal

import tyro

from intentionvla.core.run_config import add_command, comma_separated
from intentionvla.core.schema import CAMERA, CAMERAS, CONTROL_FPS, IMAGE_SIZE
from intentionvla.sim.expert import VARIATIONS
from intentionvla.sim.objects import APPEARANCES

File = Annotated[str | None, tyro.conf.arg(metavar="FILE")]


@dataclass(kw_only=True)
class CatalogFiles:
    """`--objects FILE` and `--tasks FILE`: your own objects and tasks (sim.catalog_files),
    merged into the catalog while the command runs (`with cfg.catalog():`)."""

    objects: File = None  # YAML objects file in sim/objects.yaml's format: new names add objects, existing names replace their keys (look and geometry; `like:` copies follow)
    tasks: File = None  # YAML tasks file in sim/tasks.yaml's format (tasks:, optional suites:): new names add tasks (each with a suite of its name unless a suite names it), existing names replace their keys

    def catalog(self) -> contextlib.AbstractContextManager:
        from intentionvla.sim.catalog_files import catalog_files

        return catalog_files(self.objects, self.tasks)


@dataclass(kw_only=True)
class ExpertSettings(CatalogFiles):
    """The scripted expert's suite settings that `sim expert-eval` and `sim record` share."""

    instructions: File = None  # YAML/JSON file {task_id: [instructions]} replacing the suite's
    expert_variation: Literal[VARIATIONS] = "none"  # scripted expert: 'none' = the same motion parameters every episode (imitable), 'random' = drawn per episode, hidden from the observation


@dataclass(kw_only=True)
class TasksConfig(CatalogFiles):
    """List tasks, instructions and suites."""

    json: bool = False  # print the full registry as JSON


@dataclass(kw_only=True)
class ExpertEvalConfig(ExpertSettings):
    """Success rate of the scripted expert per task."""

    suite: str = "all"
    episodes_per_task: int = 10
    seed: int = 0
    json: File = None  # write {'tasks': {task_id: {'success_rate', 'episodes'}}} here

    def validate(self) -> None:
        if self.episodes_per_task < 1:
            raise ValueError(f"--episodes-per-task must be >= 1, got {self.episodes_per_task}")


@dataclass(kw_only=True)
class VideoConfig(CatalogFiles):
    """Render one scripted-expert episode to MP4."""

    task: str
    out: str
    seed: int = 0
    instruction: str | None = None
    camera: Literal[CAMERAS] = CAMERA
    image_size: int = IMAGE_SIZE
    shadows: bool = False


@dataclass(kw_only=True)
class RecordConfig(ExpertSettings):
    """Record scripted-expert demonstrations as a LeRobot v3.0 dataset."""

    episodes_per_task: int  # expert episodes recorded per task of the suite
    out: str  # the new dataset's folder (LeRobot v3.0)
    suite: str = "train"  # the suite whose tasks are recorded (`intentionvla sim tasks`)
    seed: int = 0  # the base seed every episode's scene seed derives from (with its task, instruction and slot)
    workers: int = 1  # recording processes
    only_tasks: comma_separated(str) | None = None  # comma-separated subset of the suite's tasks
    image_size: int = IMAGE_SIZE  # camera frames are this many pixels square
    cameras: comma_separated(str, "CAMERA,...") = field(default_factory=lambda: [CAMERA])  # comma-separated: front[,wrist]
    action_noise: float = 0.0  # std (m) of noise injected into the executed position deltas, labels stay the expert's (DART: demonstrations that show how to recover; 0 = none)
    appearances: Literal[APPEARANCES] = "fixed"  # 'varied': the hand takes one of its appearances in objects.yaml per episode (other people's hands: skin tone, left / right, finger pose, a sleeved forearm); 'fixed': always the first


def _tasks(args: TasksConfig) -> int:
    from intentionvla.sim.tasks import get_suite, get_task, list_suites, list_tasks, suite_split

    rows = []
    for tid in list_tasks():
        t = get_task(tid)
        rows.append({"task_id": tid, "group": t.group, "split": "test" if t.is_test else "dev",
                     "target": t.target, "placement": t.placement,
                     "relation": t.relation, "distractors": list(t.distractors), "time_limit": t.time_limit,
                     "direct": t.direct, "intention": list(t.intention), "unseen": list(t.unseen),
                     "test": list(t.test)})
    if args.json:
        suites = {s: [e.__dict__ for e in get_suite(s)] for s in list_suites()}
        splits = {s: suite_split(s) for s in list_suites()}
        print(json.dumps({"tasks": rows, "suites": suites, "suite_splits": splits}, indent=2))
        return 0
    print(f"{'task':30} {'group':16} {'target -> placement':38} {'#int':>4} {'#unseen':>7} {'#test':>5}")
    for r in rows:
        move = f"{r['target']} {r['relation']} {r['placement']}"
        print(f"{r['task_id']:30} {r['group']:16} {move:38} {len(r['intention']):4d} {len(r['unseen']):7d} "
              f"{len(r['test']):5d}")
    for split in ("dev", "test"):
        print(f"{split} suites:", ", ".join(f"{s} ({len(get_suite(s))})" for s in list_suites() if suite_split(s) == split))
    return 0


def _suite_entries(suite: str, instructions_file: str | None):
    from intentionvla.sim.tasks import get_suite, load_instruction_file

    custom = load_instruction_file(instructions_file) if instructions_file else None
    by_task: dict[str, list] = {}
    for entry in get_suite(suite, custom):
        by_task.setdefault(entry.task_id, []).append(entry)
    return by_task


def _expert_eval(args: ExpertEvalConfig) -> int:
    from tqdm import tqdm

    from intentionvla.sim.env import IntentionSimEnv
    from intentionvla.sim.expert import run_expert_episode

    args.validate()
    by_task = _suite_entries(args.suite, args.instructions)
    env = IntentionSimEnv(cameras=())
    results = {}
    bar = tqdm(total=len(by_task) * args.episodes_per_task, desc=f"expert {args.suite}", unit="ep")
    for task_id, entries in by_task.items():
        wins = 0
        for i in range(args.episodes_per_task):
            entry = entries[i % len(entries)]
            rollout = run_expert_episode(env, task_id, entry.instruction, seed=args.seed + i, record=False,
                                         instruction_kind=entry.instruction_kind,
                                         variation=args.expert_variation)
            wins += rollout.success
            bar.update(1)
        results[task_id] = {"success_rate": wins / args.episodes_per_task, "episodes": args.episodes_per_task}
    bar.close()
    env.close()
    print(f"{'task':26} {'success':>8} {'episodes':>9}")
    for task_id, r in results.items():
        print(f"{task_id:26} {r['success_rate']:8.1%} {r['episodes']:9d}")
    if args.json:
        out = Path(args.json)
        out.parent.mkdir(parents=True, exist_ok=True)
        tmp = out.with_name(out.name + ".tmp")
        tmp.write_text(json.dumps({"suite": args.suite, "seed": args.seed, "expert_variation": args.expert_variation,
                                   "tasks": results}, indent=2))
        os.replace(tmp, out)
    return 0


def _video(args: VideoConfig) -> int:
    from intentionvla.sim.env import IntentionSimEnv
    from intentionvla.sim.expert import run_expert_episode
    from intentionvla.core.video import write_mp4

    env = IntentionSimEnv(cameras=(args.camera,), image_size=args.image_size, shadows=args.shadows)
    rollout = run_expert_episode(env, args.task, args.instruction, seed=args.seed)
    env.close()
    write_mp4(args.out, rollout.images[args.camera], fps=CONTROL_FPS)
    print(f"{args.out}: {rollout.num_steps} steps, success={rollout.success}, instruction={rollout.instruction!r}")
    return 0


def _record(args: RecordConfig) -> int:
    from intentionvla.sim.record import record_dataset
    from intentionvla.sim.tasks import load_instruction_file

    instructions = load_instruction_file(args.instructions) if args.instructions else None
    summary = record_dataset(args.suite, args.episodes_per_task, args.out, seed=args.seed, workers=args.workers,
                             tasks=args.only_tasks or None, image_size=args.image_size, instructions=instructions,
                             cameras=tuple(args.cameras),
                             variation=args.expert_variation, action_noise=args.action_noise,
                             appearances=args.appearances)
    print(json.dumps(summary, indent=2, default=str))
    return 0


def _with_catalog(func):
    """Run `func(cfg)` on the catalog with the run's --objects / --tasks files merged in."""
    def run(cfg: CatalogFiles) -> int:
        with cfg.catalog():
            return func(cfg)
    return run


def register(subparsers) -> dict:
    sim = subparsers.add_parser("sim", help="IntentionSim: tasks, scripted expert, videos, datasets, rollouts")
    sub = sim.add_subparsers(dest="sim_command", metavar="SIM_COMMAND")
    sim.set_defaults(func=lambda args: sim.print_help() or 2)
    add_command(sub, "tasks", "list tasks, instructions and suites", _with_catalog(_tasks), TasksConfig)
    add_command(sub, "expert-eval", "success rate of the scripted expert per task", _with_catalog(_expert_eval),
                ExpertEvalConfig)
    add_command(sub, "video", "render one scripted-expert episode to MP4", _with_catalog(_video), VideoConfig)
    add_command(sub, "record", "record scripted-expert demonstrations as a LeRobot v3.0 dataset",
                _with_catalog(_record), RecordConfig)
    return {"sim": sub}  # `sim rollout` is eval's episode through a server (eval.cli.extend)
