"""`intentionvla eval` (closed-loop rollouts -> results JSON) and `intentionvla report`."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

import tyro

from intentionvla.core.run_config import add_command


@dataclass
class ReportConfig:
    """Markdown + CSV tables (Table I, unseen instructions, novel objects, HRI, ablations)
    and the unseen-instruction bar chart."""

    results: Annotated[tyro.conf.Positional[list[str]], tyro.conf.arg(  # results JSON files from `intentionvla eval`
        metavar="RESULTS ...", help_behavior_hint="(required)")]
    out: str = "report"  # output folder
    quiet: bool = False  # do not print the Markdown


def register(subparsers) -> None:
    add_command(subparsers, "eval", "run closed-loop rollouts of a policy on simulator suites", run_eval)
    add_command(subparsers, "report", "turn results files into the paper's tables and chart", run_report,
                ReportConfig)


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
    from intentionvla.eval.rollout import RolloutConfig, main

    add_command(groups["sim"], "rollout", "closed-loop episode driven by a policy server", main, RolloutConfig)


def run_report(args: ReportConfig) -> int:
    from intentionvla.core.usage import usage_error
    from intentionvla.eval.report import build_report

    if not args.results:
        usage_error("intentionvla report", "the following arguments are required: results")
    markdown = build_report(args.results, args.out)
    if not args.quiet:
        print(markdown)
    print(f"wrote {Path(args.out) / 'report.md'}")
    return 0
