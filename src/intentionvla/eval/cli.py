"""`intentionvla eval` (closed-loop rollouts -> results JSON) and `intentionvla report`."""
from __future__ import annotations

import argparse
from pathlib import Path

from intentionvla.core.run_config import add_command


def register(subparsers: argparse._SubParsersAction) -> None:
    add_command(subparsers, "eval", "run closed-loop rollouts of a policy on simulator suites", run_eval)

    rp = subparsers.add_parser(
        "report", help="turn results files into the paper's tables and chart",
        description="Markdown + CSV tables (Table I, unseen instructions, novel objects, HRI, ablations) "
                    "and the unseen-instruction bar chart.")
    rp.add_argument("results", nargs="+", help="results JSON files from `intentionvla eval`")
    rp.add_argument("--out", default="report", help="output folder (default: ./report)")
    rp.add_argument("--quiet", action="store_true", help="do not print the Markdown")
    rp.set_defaults(func=run_report)


def run_eval(argv: list[str]) -> int:
    from intentionvla.core.run_config import parse
    from intentionvla.eval.config import EvalConfig

    return run(parse(EvalConfig, argv, "intentionvla eval"))


def run(cfg) -> int:
    """Evaluate an EvalConfig (eval.config): write its results file and print the rates."""
    from intentionvla.core.run_config import command_line, resolved
    from intentionvla.eval.results import write_results
    from intentionvla.eval.runner import evaluate

    cfg.validate()
    out = Path(cfg.json)
    resume_log = out.with_name(out.name + ".partial.jsonl")
    results = evaluate(cfg.policy, cfg.suite, cfg.trials, resume_log=resume_log, **cfg.evaluate_kwargs())
    results["config"]["run"] = resolved(cfg)
    results["config"]["command"] = command_line("intentionvla eval", cfg)
    write_results(out, results)
    resume_log.unlink(missing_ok=True)
    for suite, entry in results["suites"].items():
        print(f"{suite}: success {100 * entry['success_rate']:.1f}% over {entry['trials']} trials, "
              f"{entry['mean_inference_s']:.3f} s per policy call")
    config = results["config"]
    executed = config["steps_per_chunk"] or (1 if config["temporal_ensemble"] else "the whole chunk")
    print(f"steps per chunk: {executed} ({config['steps_per_chunk_from']})")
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
