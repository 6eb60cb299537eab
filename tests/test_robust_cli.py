"""Robustness of the newcomer path (issue 12, item 7): rendering works without MUJOCO_GL
set, Ctrl-C and unexpected failures end in one `error:` line (a traceback only with
--debug), and an interrupted recording resumes without lost or duplicated episodes."""
import _thread
import os
import signal
import subprocess
import sys
import threading
import time

import pytest

from intentionvla.cli import error_line, main

SCENE = '<mujoco><worldbody><light pos="0 0 3"/><geom size="1 1 .1" type="box"/></worldbody></mujoco>'


def _env_without_gl() -> dict:
    return {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "PYOPENGL_PLATFORM", "DISPLAY")}


def test_an_offscreen_gl_backend_is_picked_when_none_is_set():
    code = ("from intentionvla.cli import use_offscreen_gl; use_offscreen_gl(); import os, mujoco; "
            f"m = mujoco.MjModel.from_xml_string('{SCENE}'); r = mujoco.Renderer(m, 16, 16); "
            "r.update_scene(mujoco.MjData(m)); print(os.environ['MUJOCO_GL'], r.render().shape)")
    out = subprocess.run([sys.executable, "-c", code], env=_env_without_gl(), capture_output=True, text=True,
                         timeout=60)
    assert out.returncode == 0, out.stderr[-2000:]
    backend, shape = out.stdout.split(maxsplit=1)
    assert backend in ("egl", "osmesa") and shape.strip() == "(16, 16, 3)"


@pytest.fixture
def ctrl_c_reaches_python():
    """SIGINT as a terminal delivers it. A suite started in the background (`cmd &`, nohup)
    inherits SIGINT ignored, and then Python never sees a Ctrl-C (nor `interrupt_main`):
    correct for the commands, but these tests are about the Ctrl-C a user sends."""
    before = signal.getsignal(signal.SIGINT)
    if before is signal.SIG_IGN:
        signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    signal.signal(signal.SIGINT, before)


def test_ctrl_c_is_one_error_line(capsys, ctrl_c_reaches_python):
    import intentionvla.sim.env  # noqa: F401  (imports done: the interrupt lands in the command)
    from intentionvla.cli import build_parser

    build_parser()
    timer = threading.Timer(1.0, _thread.interrupt_main)
    timer.start()
    try:
        rc = main(["sim", "expert-eval", "--suite", "hri-static", "--episodes-per-task", "50"])
    finally:
        timer.cancel()
    assert rc == 130
    last = capsys.readouterr().err.strip().splitlines()[-1]
    assert last.startswith("error: interrupted (Ctrl-C)")


class _InterruptedWhileFinalizing:
    """The Ctrl-C arrives while the garbage collector runs this object's finalizer."""

    def __del__(self):
        _thread.interrupt_main()
        for _ in range(1000):  # bytecode runs: the signal handler runs here, inside __del__
            pass


def _command_that_collects_garbage() -> None:
    _InterruptedWhileFinalizing()  # finalized at once, in the middle of the command
    for _ in range(100):
        time.sleep(0.01)


def test_a_ctrl_c_landing_in_a_finalizer_still_stops_the_command(ctrl_c_reaches_python):
    from intentionvla.cli import ctrl_c_is_never_lost

    with pytest.raises(KeyboardInterrupt):
        with ctrl_c_is_never_lost():
            _command_that_collects_garbage()


def test_every_failure_is_one_line_naming_the_problem():
    assert error_line(KeyError("summary")) == "error: missing key 'summary'"
    assert error_line(KeyError("no camera 'x' in the dataset")) == "error: no camera 'x' in the dataset"
    line = error_line(RuntimeError("gave up after 3 attempts:\n401 Unauthorized"))
    assert line == "error: RuntimeError: gave up after 3 attempts: 401 Unauthorized (run with --debug for the traceback)"


def test_debug_shows_the_traceback(tmp_path):
    args = ["train", "stage1", "--dataset", str(tmp_path / "nope"), "--out", str(tmp_path / "o"), "--steps", "1"]
    assert main(args) == 2
    with pytest.raises(FileNotFoundError):
        main(["--debug", *args])


@pytest.mark.slow
def test_interrupted_recording_without_mujoco_gl_resumes_exactly(tmp_path):
    from intentionvla.data.lerobot_v3 import LeRobotV3Dataset

    out = tmp_path / "ds"
    cmd = [sys.executable, "-m", "intentionvla.cli", "sim", "record", "--suite", "train", "--only-tasks",
           "gluestick_on_hand,phone_on_hand", "--episodes-per-task", "3", "--out", str(out),
           "--image-size", "32"]
    proc = subprocess.Popen(cmd, env=_env_without_gl(), stderr=subprocess.PIPE, text=True)
    episodes = out / "meta" / "episodes"
    deadline = time.monotonic() + 120
    while not episodes.exists() and proc.poll() is None and time.monotonic() < deadline:  # interrupt once one episode is in
        time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    err = proc.communicate(timeout=60)[1]
    assert proc.returncode in (0, 130), err[-2000:]
    assert "Traceback" not in err
    if proc.returncode == 130:
        assert err.strip().splitlines()[-1].startswith("error: interrupted")
    done = subprocess.run(cmd, env=_env_without_gl(), capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    ds = LeRobotV3Dataset(out)
    keys = [ds.episode_meta(e)["episode_key"] for e in range(ds.num_episodes)]
    assert ds.num_episodes == 6 and len(set(keys)) == 6
    assert ds.num_frames == sum(ds.episode_length(e) for e in range(ds.num_episodes))


# -- issue 45, item 7: start-up and usage ---------------------------------------------------
def _cli(*args: str, **env: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "intentionvla.cli", *args], env={**_env_without_gl(), **env},
                          capture_output=True, text=True, timeout=120)


def test_a_bogus_mujoco_gl_is_one_line_even_for_help():
    out = _cli("--help", MUJOCO_GL="bogus")
    assert out.returncode == 2 and "Traceback" not in out.stderr
    assert out.stderr.splitlines() == ["error: MUJOCO_GL='bogus' is not a MuJoCo rendering backend: use egl or "
                                       "osmesa (offscreen), glfw or glx (a display), or unset it to pick one"]


@pytest.mark.parametrize(("env", "backend", "note"), [
    ({"PYOPENGL_PLATFORM": "glx"}, "egl", "PYOPENGL_PLATFORM=glx does not fit offscreen rendering"),
    ({"MUJOCO_GL": ""}, "egl", None),  # empty: as unset, not mujoco's windowed GLFW
    ({"MUJOCO_GL": " EGL "}, "egl", None),
    ({}, "egl", None),
])
def test_the_gl_backend_is_settled_before_mujoco_is_imported(env, backend, note):
    from intentionvla.core.gl import resolve_gl_backend

    environ = dict(env)
    said = resolve_gl_backend(environ)
    assert environ["MUJOCO_GL"] == environ["PYOPENGL_PLATFORM"] == backend
    assert (said is None) if note is None else (note in said and said.startswith("note: "))


def test_conflicting_gl_settings_are_refused_in_one_line():
    from intentionvla.core.gl import GLSettingError, resolve_gl_backend

    with pytest.raises(GLSettingError, match="MUJOCO_GL=egl but PYOPENGL_PLATFORM=osmesa: they must agree"):
        resolve_gl_backend({"MUJOCO_GL": "egl", "PYOPENGL_PLATFORM": "osmesa"})
    out = _cli("sim", "tasks", MUJOCO_GL="egl", PYOPENGL_PLATFORM="osmesa")
    assert out.returncode == 2 and len(out.stderr.splitlines()) == 1 and out.stderr.startswith("error: MUJOCO_GL")


def test_a_conflicting_pyopengl_platform_is_corrected_and_renders():
    """The report: MUJOCO_GL unset, PYOPENGL_PLATFORM=glx: EGL was picked, glx kept, rendering failed."""
    code = ("from intentionvla.cli import use_offscreen_gl; use_offscreen_gl(); import mujoco; "
            f"m = mujoco.MjModel.from_xml_string('{SCENE}'); r = mujoco.Renderer(m, 8, 8); "
            "r.update_scene(mujoco.MjData(m)); print(r.render().shape)")
    out = subprocess.run([sys.executable, "-c", code], env={**_env_without_gl(), "PYOPENGL_PLATFORM": "glx"},
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 0 and out.stdout.strip() == "(8, 8, 3)", out.stderr[-2000:]
    assert out.stderr.startswith("note: PYOPENGL_PLATFORM=glx")


@pytest.mark.parametrize(("argv", "words"), [
    (["train", "stage1", "--dataset", "d"], "intentionvla train stage1: missing --out STR"),
    (["train", "stage1", "--out", "o", "--bogus", "1"], "Unrecognized options: --bogus, 1"),
    (["train", "stage1", "--out", "o", "--steps", "abc"], "Error parsing --steps"),
    (["eval", "--policy", "expert"], "intentionvla eval: missing --suite"),
    (["serve"], "intentionvla serve: missing --policy STR"),
    (["serve", "--policy", "p", "--port", "x"], "Error parsing --port"),
    (["sim", "record", "--nope"], "intentionvla sim record: "),
    (["sim", "video", "--task", "t", "--out", "o", "--camera", "top"], "invalid choice 'top' for argument '--camera'"),
    (["report"], "intentionvla report: the following arguments are required: results"),
    (["train", "collect-poses", "--policy", "p"], "intentionvla train collect-poses: missing --out STR"),
    (["no-such-command"], "argument COMMAND: invalid choice: 'no-such-command'"),
])
def test_every_usage_error_is_one_error_line(argv, words, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("error: ") and words in err, err
    assert "--help')" in err
