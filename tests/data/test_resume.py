"""Crash safety: a writer killed mid-episode loses no finished episode, leaves a readable
dataset, and a re-run resumes without duplicating or dropping episodes."""
from __future__ import annotations

import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np

from intentionvla.data.lerobot_v3 import LeRobotV3Dataset, LeRobotV3Writer, episode_key

SEEDS = [10, 11, 12, 13, 14]
CRASH_AT = 2  # the process dies while encoding episode 2's video
CAMERAS = ("front", "wrist")

CRASHING_RECORDER = textwrap.dedent(
    """
    import importlib.util, os, sys
    from pathlib import Path
    spec = importlib.util.spec_from_file_location("data_conftest", sys.argv[1])
    helpers = importlib.util.module_from_spec(spec); spec.loader.exec_module(helpers)
    import intentionvla.data.lerobot_v3 as lv3
    from intentionvla.core.atomic import tmp_path_for

    real_encode = lv3.encode_video
    def encode_then_die(path, frames, fps):
        if f"file-{int(sys.argv[3]):03d}.mp4" in str(path):
            tmp_path_for(Path(path)).write_bytes(b"half a video")  # a torn temporary
            os._exit(17)  # like SIGKILL: no cleanup, no finally blocks
        real_encode(path, frames, fps)
    lv3.encode_video = encode_then_die

    writer = lv3.LeRobotV3Writer(sys.argv[2], cameras=("front", "wrist"), image_shape=helpers.IMAGE_SHAPE)
    for seed in map(int, sys.argv[4:]):
        ep = helpers.synthetic_episode(seed, length=6 + seed % 3, cameras=("front", "wrist"))
        writer.add_episode(ep["frames"], ep["videos"], ep["meta"])
    """
)


def test_crash_mid_episode_then_resume(tmp_path, make_episode):
    root = tmp_path / "ds"
    conftest = Path(__file__).with_name("conftest.py")
    proc = subprocess.run(
        [sys.executable, "-c", CRASHING_RECORDER, str(conftest), str(root), str(CRASH_AT), *map(str, SEEDS)],
        capture_output=True, text=True, timeout=120,
    )
    assert proc.returncode == 17, proc.stderr

    # What the crash left is a valid dataset of the finished episodes.
    assert (root / f"data/chunk-000/file-{CRASH_AT:03d}.parquet").exists()  # uncommitted leftover
    crashed = LeRobotV3Dataset(root)
    assert crashed.num_episodes == CRASH_AT
    assert crashed.episode_frames(CRASH_AT - 1)["action"].shape[0] == 6 + SEEDS[CRASH_AT - 1] % 3

    # Re-run: skip what is recorded, record the rest.
    episodes = {s: make_episode(s, length=6 + s % 3, cameras=CAMERAS) for s in SEEDS}
    with LeRobotV3Writer(root, cameras=CAMERAS, image_shape=(64, 80)) as writer:
        assert writer.num_episodes == CRASH_AT
        assert not list(root.rglob("*.tmp-*")) and not (root / f"data/chunk-000/file-{CRASH_AT:03d}.parquet").exists()
        added = [s for s, ep in episodes.items() if not writer.has_episode(episode_key(ep["meta"]))]
        for s in added:
            writer.add_episode(episodes[s]["frames"], episodes[s]["videos"], episodes[s]["meta"])
        writer.finalize()
    assert added == SEEDS[CRASH_AT:]

    ds = LeRobotV3Dataset(root)
    assert ds.num_episodes == len(SEEDS)
    assert [ds.episode_meta(e)["seed"] for e in range(ds.num_episodes)] == SEEDS
    assert ds.num_frames == sum(6 + s % 3 for s in SEEDS)
    index = np.concatenate([ds.episode_frames(e)["index"] for e in range(ds.num_episodes)])
    np.testing.assert_array_equal(index, np.arange(ds.num_frames))
    for e, s in enumerate(SEEDS):
        np.testing.assert_array_equal(ds.episode_frames(e)["observation.state"], episodes[s]["frames"]["observation.state"])
        assert ds.episode_video(e, "wrist").shape[0] == 6 + s % 3
