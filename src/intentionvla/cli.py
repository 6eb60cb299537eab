"""`intentionvla` console script: a thin dispatcher of command names.

Every package that offers commands has a `cli.py` with `register(subparsers)`; each
command's options are a typed config (a dataclass), its CLI generated from it
(core.run_config.add_command: the dispatcher hands the command its words unparsed).
`register` may return the command groups it opens ({"sim": subparsers}); a package adds
commands to another's group with `extend(groups)`, so neither imports the other.
Importing a package's CLI lazily keeps `intentionvla --help` fast.
"""
from __future__ import annotations

import _thread
import argparse
import contextlib
import importlib
import os
import signal
import sys
import threading
from collections.abc import Iterator

from intentionvla.core.gl import GLSettingError, resolve_gl_backend
from intentionvla.core.usage import OneLineParser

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
    parser = OneLineParser(
        prog="intentionvla",
        description="IntentionVLA: simulate, annotate, train, infer, evaluate and serve "
        "reasoning-guided VLA policies.",
    )
    parser.add_argument("--debug", dest="traceback", action="store_true",
                        help="show the traceback of a failure (also INTENTIONVLA_DEBUG=1)")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    modules, groups = [], {}
    for name in _COMMAND_MODULES:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as exc:  # a package not built yet
            if exc.name and exc.name.startswith(name.rsplit(".", 1)[0]):
                continue
            raise
        groups.update(module.register(sub) or {})
        modules.append(module)
    for module in modules:
        if hasattr(module, "extend"):
            module.extend(groups)
    return parser


def use_offscreen_gl() -> None:
    """MuJoCo renders offscreen; left to itself it asks for a windowed GLFW context, which a
    headless machine cannot give ("an OpenGL platform library has not been loaded"). Pick
    EGL (or OSMesa when only that is installed) unless the user chose a backend, before
    anything imports mujoco (core.gl); a setting mujoco would fail on raises GLSettingError."""
    note = resolve_gl_backend()
    if note:
        print(note, file=sys.stderr)


REDELIVER_S = 0.05  # a Ctrl-C that lands in a finalizer is delivered again this much later


def _in_finalizer(frame) -> bool:
    """Is this frame (or one it was called from) an object's `__del__`? CPython reports an
    exception raised there as "Exception ignored in ..." and drops it."""
    while frame is not None:
        if frame.f_code.co_name == "__del__":
            return True
        frame = frame.f_back
    return False


def _on_ctrl_c(signum, frame) -> None:
    if _in_finalizer(frame):  # raising here would lose the Ctrl-C: deliver it once the finalizer is done
        threading.Timer(REDELIVER_S, _thread.interrupt_main).start()
        return
    raise KeyboardInterrupt


@contextlib.contextmanager
def ctrl_c_is_never_lost() -> Iterator[None]:
    """While a command runs, a Ctrl-C that arrives while the garbage collector runs a
    finalizer (a MuJoCo renderer's, say) still stops the command (re-delivered after it)."""
    ours = threading.current_thread() is threading.main_thread() and \
        signal.getsignal(signal.SIGINT) is signal.default_int_handler
    if ours:
        signal.signal(signal.SIGINT, _on_ctrl_c)
    try:
        yield
    finally:
        if ours:
            signal.signal(signal.SIGINT, signal.default_int_handler)


def error_line(exc: BaseException) -> str:
    """One line naming what went wrong (the user-facing form of every failure)."""
    if isinstance(exc, KeyError) and exc.args and isinstance(exc.args[0], str) and " " in exc.args[0]:
        text = exc.args[0]  # our own KeyError messages ("no camera 'x' in ...")
    elif isinstance(exc, KeyError):
        text = f"missing key {exc.args[0]!r}" if exc.args else "missing key"
    elif isinstance(exc, (ValueError, FileNotFoundError, PermissionError)):
        text = str(exc)
    else:  # an unexpected kind: say which, and where to see more
        text = f"{type(exc).__name__}: {exc} (run with --debug for the traceback)"
    return "error: " + " ".join(text.split())


def _close_progress_bars() -> None:
    """End open tqdm bars first, so the error line starts a line of its own."""
    tqdm = sys.modules.get("tqdm")
    for bar in list(getattr(getattr(tqdm, "tqdm", None), "_instances", ())):
        bar.close()


def main(argv: list[str] | None = None) -> int:
    try:
        use_offscreen_gl()  # before the parser is built: building it imports mujoco
    except GLSettingError as exc:
        print(error_line(exc), file=sys.stderr)
        return 2
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # -h (0), or a usage error already said in one line (2)
        return exc.code if isinstance(exc.code, int) else 2
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        with ctrl_c_is_never_lost():
            return int(args.func(args) or 0)
    except SystemExit as exc:  # a generated CLI (core.run_config) after -h (0) or a bad flag (2, said why)
        if exc.code is None or isinstance(exc.code, int):
            return exc.code or 0
        _close_progress_bars()
        print(error_line(ValueError(str(exc.code))), file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        if args.traceback or os.environ.get("INTENTIONVLA_DEBUG"):
            raise
        _close_progress_bars()
        print("error: interrupted (Ctrl-C); what was finished is kept (re-run to resume; training with --resume)",
              file=sys.stderr)
        return 130
    except Exception as exc:
        # One clear line, no traceback (--debug or INTENTIONVLA_DEBUG=1 for one).
        if args.traceback or os.environ.get("INTENTIONVLA_DEBUG"):
            raise
        _close_progress_bars()
        print(error_line(exc), file=sys.stderr)
        return 2 if isinstance(exc, (ValueError, FileNotFoundError, KeyError, PermissionError)) else 1


if __name__ == "__main__":
    sys.exit(main())
