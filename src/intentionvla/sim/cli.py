"""`intentionvla sim ...`: list tasks, evaluate the scripted expert, render a video,
record a LeRobot dataset, and run a closed-loop rollout against a policy server."""
from __future__ import annotations

import json
import os
from pathlib import Path

from intentionvla.core.schema import CAMERA, CAMERAS, CONTROL_FPS, IMAGE_SIZE


def _tasks(args) -> int:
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


def _expert_eval(args) -> int:
    from tqdm import tqdm

    from intentionvla.sim.env import IntentionSimEnv
    from intentionvla.sim.expert import run_expert_episode

    if args.episodes_per_task < 1:
        raise ValueError(f"--episodes-per-task must be >= 1, got {args.episodes_per_task}")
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


def _video(args) -> int:
    from intentionvla.sim.env import IntentionSimEnv
    from intentionvla.sim.expert import run_expert_episode
    from intentionvla.core.video import write_mp4

    env = IntentionSimEnv(cameras=(args.camera,), image_size=args.image_size, shadows=args.shadows)
    rollout = run_expert_episode(env, args.task, args.instruction, seed=args.seed)
    env.close()
    write_mp4(args.out, rollout.images[args.camera], fps=CONTROL_FPS)
    print(f"{args.out}: {rollout.num_steps} steps, success={rollout.success}, instruction={rollout.instruction!r}")
    return 0


def _record(args) -> int:
    from intentionvla.sim.record import record_dataset
    from intentionvla.sim.tasks import load_instruction_file

    tasks = [t for t in args.only_tasks.split(",") if t] if args.only_tasks else None
    instructions = load_instruction_file(args.instructions) if args.instructions else None
    cameras = tuple(c for c in args.cameras.split(",") if c)
    summary = record_dataset(args.suite, args.episodes_per_task, args.out, seed=args.seed, workers=args.workers,
                             tasks=tasks, image_size=args.image_size, instructions=instructions, cameras=cameras,
                             variation=args.expert_variation, action_noise=args.action_noise,
                             appearances=args.appearances)
    print(json.dumps(summary, indent=2, default=str))
    return 0


def add_expert_arguments(parser) -> None:
    from intentionvla.sim.expert import VARIATIONS

    parser.add_argument("--expert-variation", default="none", choices=VARIATIONS,
                        help="scripted expert: 'none' = the same motion parameters every episode (imitable), "
                             "'random' = drawn per episode, hidden from the observation")


def add_catalog_arguments(parser) -> None:
    """`--objects FILE` and `--tasks FILE`: your own objects and tasks (sim.catalog_files)."""
    parser.add_argument("--objects", metavar="FILE",
                        help="YAML objects file in sim/objects.yaml's format: new names add objects, existing "
                             "names replace their keys (look and geometry; `like:` copies follow)")
    parser.add_argument("--tasks", metavar="FILE",
                        help="YAML tasks file in sim/tasks.yaml's format (tasks:, optional suites:): new names add "
                             "tasks (each with a suite of its name unless a suite names it), existing names "
                             "replace their keys")


def _with_catalog(func):
    """Run `func(args)` on the catalog with the run's --objects / --tasks files merged in."""
    def run(args) -> int:
        from intentionvla.sim.catalog_files import catalog_files

        with catalog_files(args.objects, args.tasks):
            return func(args)
    return run


def register(subparsers) -> dict:
    sim = subparsers.add_parser("sim", help="IntentionSim: tasks, scripted expert, videos, datasets, rollouts")
    sub = sim.add_subparsers(dest="sim_command", metavar="SIM_COMMAND")
    sim.set_defaults(func=lambda args: sim.print_help() or 2)

    p = sub.add_parser("tasks", help="list tasks, instructions and suites")
    p.add_argument("--json", action="store_true", help="print the full registry as JSON")
    add_catalog_arguments(p)
    p.set_defaults(func=_with_catalog(_tasks))

    p = sub.add_parser("expert-eval", help="success rate of the scripted expert per task")
    p.add_argument("--suite", default="all")
    p.add_argument("--episodes-per-task", type=int, default=10)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--instructions", help="YAML/JSON file {task_id: [instructions]} replacing the suite's")
    p.add_argument("--json", help="write {'tasks': {task_id: {'success_rate', 'episodes'}}} here")
    add_expert_arguments(p)
    add_catalog_arguments(p)
    p.set_defaults(func=_with_catalog(_expert_eval))

    p = sub.add_parser("video", help="render one scripted-expert episode to MP4")
    p.add_argument("--task", required=True)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", required=True)
    p.add_argument("--instruction")
    p.add_argument("--camera", default=CAMERA, choices=CAMERAS)
    p.add_argument("--image-size", type=int, default=IMAGE_SIZE)
    p.add_argument("--shadows", action="store_true")
    add_catalog_arguments(p)
    p.set_defaults(func=_with_catalog(_video))

    p = sub.add_parser("record", help="record scripted-expert demonstrations as a LeRobot v3.0 dataset")
    p.add_argument("--suite", default="train")
    p.add_argument("--episodes-per-task", type=int, required=True)
    p.add_argument("--out", required=True)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--workers", type=int, default=1)
    p.add_argument("--only-tasks", help="comma-separated subset of the suite's tasks")
    p.add_argument("--image-size", type=int, default=IMAGE_SIZE)
    p.add_argument("--cameras", default=CAMERA, help="comma-separated: front[,wrist]")
    p.add_argument("--instructions", help="YAML/JSON file {task_id: [instructions]} replacing the suite's")
    add_expert_arguments(p)
    p.add_argument("--action-noise", type=float, default=0.0,
                   help="std (m) of noise injected into the executed position deltas, labels stay the "
                        "expert's (DART: demonstrations that show how to recover; 0 = none)")
    from intentionvla.sim.objects import APPEARANCES

    p.add_argument("--appearances", default="fixed", choices=APPEARANCES,
                   help="'varied': the hand takes one of its appearances in objects.yaml per episode (other "
                        "people's hands: skin tone, left / right, finger pose, a sleeved forearm); 'fixed': "
                        "always the first")
    add_catalog_arguments(p)
    p.set_defaults(func=_with_catalog(_record))
    return {"sim": sub}  # `sim rollout` is eval's episode through a server (eval.cli.extend)
