"""Worker processes that end with their parent.

A pool's workers outlive a parent killed by SIGTERM or SIGKILL (no exit handler runs to
stop them) and keep their policy and simulator, about 1 GB each, until killed by hand. A
worker started through `init_watched` runs a daemon thread that checks every `POLL_S`
whether its parent is still the process that started it (`os.getppid()` changes when the
parent dies and the worker is re-parented) and ends the worker at once when it is not:
parent-death is noticed whatever killed the parent, and even while the worker computes.

    ProcessPoolExecutor(n, initializer=init_watched, initargs=(os.getpid(), init, *args))
"""
from __future__ import annotations

import os
import threading
import time
from collections.abc import Callable
from typing import Any

POLL_S = 0.2  # how often a worker looks for its parent
EXIT_CODE = 75  # what a worker whose parent died exits with


def watch_parent(parent_pid: int, poll_s: float = POLL_S) -> None:
    """End this process (os._exit) as soon as `parent_pid` is no longer its parent."""
    if os.getppid() != parent_pid:  # the parent died before the worker got here
        os._exit(EXIT_CODE)

    def watch() -> None:
        while os.getppid() == parent_pid:
            time.sleep(poll_s)
        os._exit(EXIT_CODE)  # no cleanup: the results it could still send have no reader

    threading.Thread(target=watch, name="parent-watch", daemon=True).start()


def init_watched(parent_pid: int, initializer: Callable[..., Any] | None = None, *initargs: Any) -> None:
    """A pool initializer: watch the parent (`watch_parent`), then run `initializer(*initargs)`."""
    watch_parent(parent_pid)
    if initializer is not None:
        initializer(*initargs)
