"""`intentionvla ladder`: where does a failure live? Train and evaluate each rung of the
diagnostic ladder (privileged state -> frozen vision -> full policy) on the same data,
action expert and evaluation harness, and write one JSON."""
from __future__ import annotations

from intentionvla.core.run_config import add_command, parse


def register(subparsers) -> None:
    add_command(subparsers, "ladder", "diagnostic ladder: train and evaluate rung 0 (privileged state) and up", run)


def run(argv: list[str]) -> int:
    from .run import LadderConfig, format_report, run_ladder

    report = run_ladder(parse(LadderConfig, argv, "intentionvla ladder"))
    print(format_report(report))
    return 0
