"""`intentionvla` console script: a thin dispatcher.

Every package that offers commands has a `cli.py` with `register(subparsers)`; each
registered parser sets `func` (a callable taking the parsed namespace and returning an
exit code). Importing a package's CLI lazily keeps `intentionvla --help` fast.
"""
from __future__ import annotations

import argparse
import importlib
import sys

# (package module, group name or None for top-level commands)
_COMMAND_MODULES = (
    "intentionvla.sim.cli",
    "intentionvla.annotate.cli",
    "intentionvla.train.cli",
    "intentionvla.infer.cli",
    "intentionvla.eval.cli",
    "intentionvla.ladder.cli",
    "intentionvla.serve.cli",
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="intentionvla",
        description="IntentionVLA: simulate, annotate, train, infer, evaluate and serve "
        "reasoning-guided VLA policies.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in _COMMAND_MODULES:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as exc:  # a package not built yet
            if exc.name and exc.name.startswith(name.rsplit(".", 1)[0]):
                continue
            raise
        module.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except (ValueError, FileNotFoundError, KeyError) as exc:
        # Bad input: one clear line, no traceback (set INTENTIONVLA_DEBUG=1 for one).
        import os

        if os.environ.get("INTENTIONVLA_DEBUG"):
            raise
        print(f"error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
