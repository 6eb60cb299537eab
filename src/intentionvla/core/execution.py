"""How a checkpoint's action chunks are meant to be executed, defined once: stage 2 writes
it into the checkpoint's config.json (`execution_extra`, under extra), and everything that
runs a checkpoint reads it without loading the model (`checkpoint_steps_per_chunk`):
eval, sim rollout, the benchmarks, and the server, which tells its clients."""
from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

EXECUTION = "execution"  # config.json extra: how the checkpoint's chunks are meant to be executed


def execution_extra(steps_per_chunk: int) -> dict[str, Any]:
    """The `extra` entry of a checkpoint meant to execute `steps_per_chunk` actions of each
    chunk before the next call."""
    return {EXECUTION: {"steps_per_chunk": int(steps_per_chunk)}}


def checked_steps(value: Any, where: str) -> int | None:
    """A recorded steps_per_chunk (an integer >= 1, or None), or a clear error naming `where`."""
    if value is not None and (isinstance(value, bool) or not isinstance(value, int) or value < 1):
        raise ValueError(f"{where}: steps_per_chunk must be an integer >= 1 (or absent), got {value!r}")
    return value


def checkpoint_steps_per_chunk(path: str | os.PathLike) -> int | None:
    """The actions the checkpoint at `path` is meant to execute from each chunk before the
    next call, as its recipe measured them; None for one saved without it (the whole chunk)."""
    try:
        data = json.loads((Path(path) / "config.json").read_text())
    except (OSError, json.JSONDecodeError):
        return None
    extra = data.get("extra") if isinstance(data, dict) else None
    execution = (extra or {}).get(EXECUTION) or {}
    return checked_steps(execution.get("steps_per_chunk"), f"{Path(path) / 'config.json'} extra.execution")
