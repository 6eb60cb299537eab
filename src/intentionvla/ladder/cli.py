"""`intentionvla ladder`: where does a failure live? Train and evaluate each rung of the
diagnostic ladder (privileged state -> frozen vision -> full policy) on the same data,
action expert and evaluation harness, and write one JSON."""
from __future__ import annotations

import dataclasses

from intentionvla.core.run_config import add_command, parse, pop_config


def register(subparsers) -> None:
    add_command(subparsers, "ladder", "diagnostic ladder: train and evaluate rung 0 (privileged state) and up", run)


def run(argv: list[str]) -> int:
    from intentionvla.train.recipe import RECIPES

    from .run import LadderConfig, format_report, run_ladder

    name, argv = pop_config(argv, RECIPES, default="sim-best")  # rung 2's recipe; --recipe.FIELD overrides it
    default = LadderConfig(out="", config=name, recipe=dataclasses.replace(RECIPES[name]))
    cfg = parse(LadderConfig, argv, f"intentionvla ladder [--config {'|'.join(RECIPES)}]", default=default)
    if not cfg.out:
        raise ValueError("--out is required (the folder for the dataset, the rungs and their logs)")
    report = run_ladder(cfg)
    print(format_report(report))
    return 0
