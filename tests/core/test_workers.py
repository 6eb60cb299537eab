"""Issue 45, item 6: rollout workers end with their parent, whatever ends it (SIGTERM,
SIGINT, SIGKILL); before, SIGTERM to `intentionvla eval --workers 2` left both workers
running (1 GB each) until killed by hand."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import psutil
import pytest

# A parent that starts a spawn pool whose workers are watched, prints their pids, and waits.
PARENT = """
import concurrent.futures, multiprocessing as mp, os, sys, time
from intentionvla.core.workers import init_watched
pool = concurrent.futures.ProcessPoolExecutor(2, mp_context=mp.get_context("spawn"), initializer=init_watched,
                                              initargs=(os.getpid(), None))
futures = [pool.submit(time.sleep, 120) for _ in range(2)]
while len(pool._processes) < 2 or any(not p.is_alive() for p in pool._processes.values()):
    time.sleep(0.05)
time.sleep(1.0)  # the initializers have run
print(" ".join(str(pid) for pid in pool._processes), flush=True)
while True:
    time.sleep(1)
"""


def _gone_within(pids: list[int], seconds: float) -> bool:
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        alive = [p for p in pids if psutil.pid_exists(p) and psutil.Process(p).status() != psutil.STATUS_ZOMBIE]
        if not alive:
            return True
        time.sleep(0.05)
    return False


def _kill_all(pids: list[int]) -> None:
    for pid in pids:
        try:
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass


@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGTERM])
def test_watched_workers_end_when_their_parent_is_killed(sig):
    parent = subprocess.Popen([sys.executable, "-c", PARENT], stdout=subprocess.PIPE, text=True)
    workers = [int(p) for p in parent.stdout.readline().split()]
    try:
        assert len(workers) == 2 and all(psutil.pid_exists(p) for p in workers)
        parent.send_signal(sig)
        parent.wait(timeout=10)
        assert _gone_within(workers, 5.0), "workers outlived their parent"
    finally:
        _kill_all(workers)


def test_a_worker_whose_parent_is_already_gone_ends_at_once():
    code = ("from intentionvla.core.workers import watch_parent; import time; watch_parent(1); "
            "time.sleep(30); print('still here')")
    start = time.perf_counter()
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 75 and "still here" not in out.stdout and time.perf_counter() - start < 20


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT, signal.SIGKILL])
def test_eval_workers_end_with_the_eval(tmp_path, sig):
    """The real command: `intentionvla eval --workers 2` (the scripted expert, two workers)."""
    env = {**os.environ, "MUJOCO_GL": "egl", "PYOPENGL_PLATFORM": "egl"}
    cmd = [sys.executable, "-m", "intentionvla.cli", "eval", "--policy", "expert", "--suite", "id-direct",
           "--trials", "20", "--workers", "2", "--json", str(tmp_path / "r.json"), "--no-progress"]
    parent = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    deadline, workers = time.monotonic() + 120, []
    while time.monotonic() < deadline and len(workers) < 2:
        workers = [c.pid for c in psutil.Process(parent.pid).children() if "spawn_main" in " ".join(c.cmdline())]
        time.sleep(0.2)
    try:
        assert len(workers) == 2, parent.stderr.read() if parent.poll() is not None else "no workers"
        time.sleep(3)  # they are loading or rolling out now
        parent.send_signal(sig)
        parent.wait(timeout=120)
        assert _gone_within(workers, 10.0), "rollout workers outlived the eval"
    finally:
        parent.kill()
        _kill_all(workers)
