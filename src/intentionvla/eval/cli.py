"""`intentionvla eval` (closed-loop rollouts -> results JSON) and `intentionvla report`."""
from __future__ import annotations

import argparse
import shlex
from pathlib import Path


def positive_int(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1, got {text}")
    return value


def register(subparsers: argparse._SubParsersAction) -> None:
    ev = subparsers.add_parser(
        "eval", help="run closed-loop rollouts of a policy on simulator suites",
        description="Roll a policy out in the simulator; write success rates per suite and task.")
    ev.add_argument("--policy", required=True,
                    help="checkpoint folder, 'expert' for the scripted expert (an upper bound), or a policy "
                         "server's ws://HOST:PORT (key: $INTENTIONVLA_API_KEY)")
    ev.add_argument("--suite", required=True, help="suite name(s), comma separated (e.g. id-direct,id-intention)")
    ev.add_argument("--trials", type=positive_int, required=True, help="rollouts per task")
    ev.add_argument("--seed", type=int, default=0, help="base seed; each trial's seed derives from it")
    ev.add_argument("--workers", type=positive_int, default=1, help="parallel rollout processes")
    ev.add_argument("--instructions", help="YAML/JSON instruction file replacing the suite's instructions")
    ev.add_argument("--video-dir", help="write one mp4 per rollout here")
    ev.add_argument("--steps-per-chunk", type=positive_int, default=None,
                    help="actions executed per policy call (default: the whole chunk; 1 with ensembling)")
    ev.add_argument("--temporal-ensemble", action="store_true",
                    help="average overlapping chunks with exponential weights (ACT)")
    ev.add_argument("--ensemble-decay", type=float, default=0.01, help="weight decay of temporal ensembling")
    ev.add_argument("--refresh-every", type=positive_int, default=None,
                    help="decode fresh reasoning only every K control steps, reusing the last one in between "
                         "(default: every chunk)")
    ev.add_argument("--max-steps", type=positive_int, default=None,
                    help="step limit per rollout (default and upper bound: the task's time limit)")
    ev.add_argument("--label", help="the model's name in reports (default: its policy type)")
    ev.add_argument("--ablation", help="ablation tag(s) for the report, comma separated: full, no-intention, "
                    "no-spatial, no-compact, vlm-and-expert, expert-only")
    ev.add_argument("--json", required=True, help="results file to write")
    ev.add_argument("--no-progress", action="store_true", help="no progress bar")
    ev.set_defaults(func=run_eval)

    rp = subparsers.add_parser(
        "report", help="turn results files into the paper's tables and chart",
        description="Markdown + CSV tables (Table I, unseen instructions, novel objects, HRI, ablations) "
                    "and the unseen-instruction bar chart.")
    rp.add_argument("results", nargs="+", help="results JSON files from `intentionvla eval`")
    rp.add_argument("--out", default="report", help="output folder (default: ./report)")
    rp.add_argument("--quiet", action="store_true", help="do not print the Markdown")
    rp.set_defaults(func=run_report)


def _command_line(args: argparse.Namespace) -> str:
    """The equivalent command, recorded in the results for reproduction."""
    parts = ["intentionvla", "eval"]
    for key in ("policy", "suite", "trials", "seed", "workers", "instructions", "video_dir",
                "steps_per_chunk", "ensemble_decay", "refresh_every", "max_steps", "label", "ablation", "json"):
        value = getattr(args, key)
        if value is not None and not (key == "ensemble_decay" and not args.temporal_ensemble):
            parts += [f"--{key.replace('_', '-')}", str(value)]
    if args.temporal_ensemble:
        parts.append("--temporal-ensemble")
    return shlex.join(parts)


def run_eval(args: argparse.Namespace) -> int:
    from intentionvla.eval.results import write_results
    from intentionvla.eval.runner import evaluate

    out = Path(args.json)
    resume_log = out.with_name(out.name + ".partial.jsonl")
    results = evaluate(
        args.policy, args.suite, args.trials, seed=args.seed, workers=args.workers,
        instructions=args.instructions, video_dir=args.video_dir, steps_per_chunk=args.steps_per_chunk,
        temporal_ensemble=args.temporal_ensemble, max_steps=args.max_steps, ensemble_decay=args.ensemble_decay,
        refresh_every=args.refresh_every, label=args.label, ablation=args.ablation, resume_log=resume_log, progress=not args.no_progress,
    )
    results["config"]["command"] = _command_line(args)
    write_results(out, results)
    resume_log.unlink(missing_ok=True)
    for suite, entry in results["suites"].items():
        print(f"{suite}: success {100 * entry['success_rate']:.1f}% over {entry['trials']} trials, "
              f"{entry['mean_inference_s']:.3f} s per policy call")
    print(f"wrote {out}")
    return 0


def extend(groups: dict) -> None:
    """`sim rollout`: one simulator episode driven by a policy server, through eval's own
    episode loop (registered here, so the simulator package imports neither)."""
    from intentionvla.eval.rollout import add_arguments, main

    p = groups["sim"].add_parser("rollout", help="closed-loop episode driven by a policy server")
    add_arguments(p)
    p.set_defaults(func=main)


def run_report(args: argparse.Namespace) -> int:
    from intentionvla.eval.report import build_report

    markdown = build_report(args.results, args.out)
    if not args.quiet:
        print(markdown)
    print(f"wrote {Path(args.out) / 'report.md'}")
    return 0
