"""One writer per output: an exclusive, non-blocking `flock` on a lock file beside the
folder a run writes (`.<name>.lock` in its parent). Beside, not inside: a checkpoint
folder is replaced by a rename at every save, which would take a lock file inside with it.
The kernel drops the lock when its holder dies (even by SIGKILL), so none goes stale; the
empty lock file stays (removing it would race a waiting writer).
"""
from __future__ import annotations

import contextlib
import fcntl
import os
from collections.abc import Iterator
from pathlib import Path


class BusyError(ValueError):
    """Another process is writing the same output."""


def lock_path(target: str | os.PathLike) -> Path:
    target = Path(target).absolute()
    return target.parent / f".{target.name}.lock"


@contextlib.contextmanager
def exclusive_writer(target: str | os.PathLike, flag: str = "--out") -> Iterator[None]:
    """Hold the writer's lock of `target` for the block; `BusyError` naming the holder's
    pid at once if another process holds it."""
    path = lock_path(target)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 32, 0).decode("ascii", "replace").strip() or "unknown"
            raise BusyError(f"{flag} {target} is being written by another run (pid {holder}): wait for it to "
                            f"finish, or choose another {flag}") from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        yield
    finally:
        os.close(fd)  # releases the lock
