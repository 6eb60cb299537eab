"""Real recordings: the simulator's env + scripted expert into a LeRobot v3.0 dataset."""
from __future__ import annotations

import json

import numpy as np
import pytest

pytest.importorskip("intentionvla.sim.expert", reason="the simulator's scripted expert is not built yet")

from intentionvla.data.lerobot_v3 import LeRobotV3Dataset, LeRobotV3Writer  # noqa: E402
from intentionvla.sim import record  # noqa: E402
from intentionvla.sim.tasks import get_task  # noqa: E402

TASK = "phone_on_hand"


def test_tiny_real_recording(tmp_path):
    out = tmp_path / "rec"
    summary = record.record_dataset("train", 2, out, seed=3, tasks=[TASK], image_size=64)
    assert (summary["episodes"], summary["recorded"], summary["skipped"], summary["failed"]) == (2, 2, 0, [])
    ds = LeRobotV3Dataset(out)
    assert ds.num_episodes == 2 and ds.num_frames == summary["frames"] and ds.fps == 10
    task = get_task(TASK)
    assert [ds.episode_meta(e)["instruction"] for e in range(2)] == [task.direct, task.intention[0]]
    for e in range(2):
        meta = ds.episode_meta(e)
        assert meta["task_id"] == TASK and meta["target_object"] == task.target
        assert meta["placement_object"] == task.placement and len(meta["object_names"]) == 5
        assert json.loads(meta["episode_key"])[:3] == [TASK, meta["instruction"], e]
        calib = meta["calibration"]["front"]
        assert (calib["width"], calib["height"]) == (64, 64) and np.asarray(calib["K"]).shape == (3, 3)
        frames = ds.episode_frames(e)
        length = ds.episode_length(e)
        boxes = frames["observation.gt_boxes"]
        assert boxes.shape == (length, 6, 4) and np.isnan(boxes[:, 5]).all()
        seen = np.isfinite(boxes[:, :5]).all(-1)
        assert seen[:, 0].mean() > 0.5  # the target is visible most of the time
        xyxy = boxes[:, :5][seen]
        assert (xyxy[:, 0] < xyxy[:, 2]).all() and (xyxy[:, 1] < xyxy[:, 3]).all() and xyxy.max() <= 64
        assert np.isfinite(frames["observation.state"]).all() and np.isfinite(frames["action"]).all()
        gripper = frames["action"][:, 6]
        assert gripper.min() < 0.5 < gripper.max()  # the expert closes and opens the gripper
        assert ds.episode_video(e, "front").shape == (length, 64, 64, 3)
    assert set(ds.stats) >= {"action", "observation.state", "observation.images.front"}


def test_lerobot_loads_a_real_recording(tmp_path, lerobot_loader):
    out = tmp_path / "rec"
    record.record_dataset("train", 1, out, seed=5, tasks=["phone_on_charger"], image_size=64)
    ours = LeRobotV3Dataset(out)
    last = ours.episode_length(0) - 1
    result = lerobot_loader(out, tmp_path / "lerobot_out", [0, last])
    assert (result["len"], result["num_episodes"], result["fps"]) == (ours.num_frames, 1, 10)
    for n, i in enumerate((0, last)):
        assert result["items"][n]["task"] == ours.episode_meta(0)["instruction"]
        mine = ours.frame(0, i)
        for key in ("observation.state", "action", "observation.gt_boxes"):
            np.testing.assert_array_equal(np.load(tmp_path / f"lerobot_out/{n}.{key}.npy"), mine[key])
        image = np.load(tmp_path / f"lerobot_out/{n}.observation.images.front.npy")
        theirs = np.rint(image.transpose(1, 2, 0) * 255).astype(np.uint8)
        np.testing.assert_array_equal(theirs, mine["observation.images.front"])


def test_interrupted_recording_resumes_without_duplicates(tmp_path, monkeypatch):
    out = tmp_path / "rec"
    real_add = LeRobotV3Writer.add_episode
    calls = {"n": 0}

    def add_then_interrupt(self, *args, **kwargs):
        calls["n"] += 1
        if calls["n"] == 2:
            raise KeyboardInterrupt  # Ctrl-C while the second episode is being written
        return real_add(self, *args, **kwargs)

    monkeypatch.setattr(LeRobotV3Writer, "add_episode", add_then_interrupt)
    with pytest.raises(KeyboardInterrupt):
        record.record_dataset("train", 3, out, tasks=[TASK], image_size=48)
    assert LeRobotV3Dataset(out).num_episodes == 1
    monkeypatch.setattr(LeRobotV3Writer, "add_episode", real_add)
    summary = record.record_dataset("train", 3, out, tasks=[TASK], image_size=48)
    assert (summary["skipped"], summary["recorded"], summary["episodes"]) == (1, 2, 3)
    ds = LeRobotV3Dataset(out)
    keys = [json.loads(ds.episode_meta(e)["episode_key"]) for e in range(3)]
    assert [k[2] for k in keys] == [0, 1, 2]  # slots in order, none twice, none missing


def test_record_bad_arguments(tmp_path):
    with pytest.raises(ValueError, match="unknown suite"):
        record.record_dataset("nope", 1, tmp_path / "a")
    with pytest.raises(ValueError, match=r"tasks \['nope'\] are not in suite 'train'"):
        record.record_dataset("train", 1, tmp_path / "a", tasks=["nope"])
    with pytest.raises(ValueError, match="episodes_per_task must be at least 1"):
        record.record_dataset("train", 0, tmp_path / "a")
    with pytest.raises(ValueError, match="action_noise"):
        record.record_dataset("train", 1, tmp_path / "a", action_noise=-0.001)
    assert not (tmp_path / "a").exists()  # nothing written for a bad argument


def test_a_noisy_recording_says_so_and_does_not_resume_another(tmp_path):
    """The action noise is in info.json's source (absent at 0, so older datasets keep theirs),
    and a dataset recorded without it is not continued with it."""
    out = tmp_path / "rec"
    record.record_dataset("train", 1, out, tasks=[TASK], cameras=())
    assert "action_noise" not in LeRobotV3Dataset(out).info["source"]["expert"]
    with pytest.raises(ValueError, match="action_noise': 0.005}.*Use another output folder"):
        record.record_dataset("train", 2, out, tasks=[TASK], cameras=(), action_noise=0.005)
    assert LeRobotV3Dataset(out).num_episodes == 1
    record.record_dataset("train", 1, tmp_path / "noisy", tasks=[TASK], cameras=(), action_noise=0.005)
    assert LeRobotV3Dataset(tmp_path / "noisy").info["source"]["expert"]["action_noise"] == 0.005


def test_seeds_are_deterministic_and_distinct():
    job = record.Job(TASK, "x", "direct", slot=0, base_seed=0)
    assert job.seed(0) == record.Job(TASK, "x", "direct", 0, 0).seed(0)
    seeds = {record.Job(t, i, "direct", k, b).seed(a) for t in ("a", "b") for i in ("x", "y")
             for k in range(3) for b in (0, 1) for a in range(2)}
    assert len(seeds) == 2 * 2 * 3 * 2 * 2


@pytest.mark.slow
def test_parallel_workers_give_the_same_dataset(tmp_path):
    one = record.record_dataset("train", 2, tmp_path / "w1", tasks=[TASK], image_size=48, workers=1)
    two = record.record_dataset("train", 2, tmp_path / "w2", tasks=[TASK], image_size=48, workers=2)
    assert one["frames"] == two["frames"]
    a, b = LeRobotV3Dataset(tmp_path / "w1"), LeRobotV3Dataset(tmp_path / "w2")
    for e in range(2):
        for key in ("action", "observation.state", "observation.gt_boxes"):
            np.testing.assert_array_equal(a.episode_frames(e)[key], b.episode_frames(e)[key])
        # Rendered frames are identical; x264 occasionally makes different (lossy) choices
        # for identical input across runs, so compare decoded videos with a small tolerance.
        diff = np.abs(a.episode_video(e, "front").astype(int) - b.episode_video(e, "front"))
        assert diff.mean() < 0.5 and diff.max() <= 12
