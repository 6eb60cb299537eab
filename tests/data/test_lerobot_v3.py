"""LeRobot v3.0 writer/reader: round trip, on-disk layout, stats, keys."""
from __future__ import annotations

import json

import numpy as np
import pyarrow.parquet as pq
import pytest

from intentionvla.data.lerobot_v3 import (
    DATA_PATH,
    VIDEO_PATH,
    LeRobotV3Dataset,
    LeRobotV3Writer,
    episode_key,
)

LOW_DIM = ["observation.state", "observation.joints", "action", "observation.gt_boxes"]


def test_round_trip_frames_meta_and_video(synthetic_dataset):
    root, episodes = synthetic_dataset
    ds = LeRobotV3Dataset(root)
    assert ds.num_episodes == 3 and ds.num_frames == 9 + 12 + 7 == len(ds)
    assert ds.fps == 10 and ds.camera_keys == ["front", "wrist"]
    assert ds.tasks == [episodes[0]["meta"]["instruction"], episodes[1]["meta"]["instruction"]]
    start = 0
    for e, ep in enumerate(episodes):
        meta = ds.episode_meta(e)
        for key, value in ep["meta"].items():
            assert meta[key] == value, key  # calibration comes back as the same dict
        assert meta["task"] == ep["meta"]["instruction"] and meta["episode_key"] == episode_key(ep["meta"])
        frames = ds.episode_frames(e)
        length = len(ep["frames"]["action"])
        for key in LOW_DIM:
            np.testing.assert_array_equal(frames[key], ep["frames"][key])  # NaN == NaN here
        np.testing.assert_allclose(frames["timestamp"], np.arange(length) / 10, atol=1e-6)
        np.testing.assert_array_equal(frames["frame_index"], np.arange(length))
        np.testing.assert_array_equal(frames["index"], np.arange(start, start + length))
        assert set(frames["episode_index"]) == {e}
        start += length
        for cam in ("front", "wrist"):
            video = ds.episode_video(e, cam)
            assert video.shape == ep["videos"][cam].shape and video.dtype == np.uint8
            err = np.abs(video.astype(int) - ep["videos"][cam])
            assert err.mean() < 2.5 and np.percentile(err, 99) < 12
    item = ds.frame(1, 5)
    np.testing.assert_array_equal(item["action"], episodes[1]["frames"]["action"][5])
    np.testing.assert_array_equal(item["observation.images.front"], ds.episode_video(1, "front")[5])
    assert item["task"] == episodes[1]["meta"]["instruction"]


def test_on_disk_layout_matches_lerobot_v3(synthetic_dataset):
    root, _ = synthetic_dataset
    files = sorted(str(p.relative_to(root)) for p in root.rglob("*") if p.is_file())
    expected = ["meta/episodes/chunk-000/file-000.parquet", "meta/info.json", "meta/stats.json", "meta/tasks.parquet"]
    for e in range(3):
        expected.append(DATA_PATH.format(chunk_index=0, file_index=e))
        for cam in ("front", "wrist"):
            expected.append(VIDEO_PATH.format(video_key=f"observation.images.{cam}", chunk_index=0, file_index=e))
    assert files == sorted(expected)

    info = json.loads((root / "meta/info.json").read_text())
    assert info["codebase_version"] == "v3.0" and info["robot_type"] == "widowx250s"
    assert info["data_path"] == "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
    assert info["video_path"] == "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
    assert (info["total_episodes"], info["total_frames"], info["total_tasks"], info["chunks_size"]) == (3, 28, 2, 1000)
    assert info["splits"] == {"train": "0:3"}
    feats = info["features"]
    assert feats["observation.gt_boxes"] == {"dtype": "float32", "shape": [6, 4], "names": ["object", "xyxy"]}
    assert feats["observation.state"]["shape"] == [7] and feats["action"]["names"][-1] == "gripper"
    assert feats["index"] == {"dtype": "int64", "shape": [1], "names": None}
    front = feats["observation.images.front"]
    assert front["dtype"] == "video" and front["shape"] == [64, 80, 3]
    assert front["info"]["video.codec"] == "h264" and front["info"]["video.fps"] == 10

    tasks = pq.read_table(root / "meta/tasks.parquet")
    assert tasks.column_names == ["task_index", "__index_level_0__"] and b"pandas" in tasks.schema.metadata
    episodes = pq.read_table(root / "meta/episodes/chunk-000/file-000.parquet")
    lerobot_columns = {"episode_index", "tasks", "length", "data/chunk_index", "data/file_index",
                       "dataset_from_index", "dataset_to_index", "meta/episodes/chunk_index",
                       "meta/episodes/file_index", "videos/observation.images.front/from_timestamp",
                       "videos/observation.images.front/to_timestamp", "videos/observation.images.wrist/file_index"}
    ours = {"task_id", "instruction", "instruction_kind", "target_object", "placement_object",
            "object_names", "calibration", "seed", "episode_key", "stats/action/mean"}
    assert lerobot_columns | ours <= set(episodes.column_names)
    assert episodes["dataset_to_index"].to_pylist() == [9, 21, 28]
    assert episodes["videos/observation.images.front/to_timestamp"].to_pylist() == [0.9, 1.2, 0.7]


def test_stats_json_is_exact_for_low_dim_and_per_channel_for_images(synthetic_dataset):
    root, episodes = synthetic_dataset
    stats = LeRobotV3Dataset(root).stats
    actions = np.concatenate([ep["frames"]["action"] for ep in episodes]).astype(np.float64)
    np.testing.assert_allclose(stats["action"]["mean"], actions.mean(0), rtol=1e-6)
    np.testing.assert_allclose(stats["action"]["std"], actions.std(0), rtol=1e-5)
    np.testing.assert_allclose(stats["action"]["q01"], np.quantile(actions, 0.01, axis=0), rtol=1e-6)
    np.testing.assert_allclose(stats["action"]["q99"], np.quantile(actions, 0.99, axis=0), rtol=1e-6)
    assert stats["action"]["count"].tolist() == [28]
    boxes = stats["observation.gt_boxes"]
    assert boxes["mean"].shape == (6, 4) and np.isnan(boxes["mean"][5]).all() and np.isfinite(boxes["mean"][:5]).all()
    front = stats["observation.images.front"]
    assert front["mean"].shape == (3, 1, 1) and 0 <= front["min"].min() <= front["max"].max() <= 1
    pixels = np.concatenate([ep["videos"]["front"] for ep in episodes]).reshape(-1, 3) / 255.0
    np.testing.assert_allclose(front["mean"].ravel(), pixels.mean(0), atol=0.02)


def test_has_episode_and_duplicate_keys(tmp_path, make_episode):
    ep = make_episode(4)
    with LeRobotV3Writer(tmp_path / "ds", cameras=("front",), image_shape=(64, 80)) as writer:
        assert not writer.has_episode(episode_key(ep["meta"]))
        assert writer.add_episode(ep["frames"], ep["videos"], ep["meta"]) == 0
        assert writer.has_episode(episode_key(ep["meta"]))
        with pytest.raises(ValueError, match="already recorded"):
            writer.add_episode(ep["frames"], ep["videos"], ep["meta"])
        assert writer.add_episode(ep["frames"], ep["videos"], ep["meta"], key="slot-7") == 1
        assert writer.has_episode("slot-7") and writer.num_episodes == 2
    assert LeRobotV3Dataset(tmp_path / "ds").episode_meta(1)["episode_key"] == "slot-7"


def test_reader_keeps_one_decoded_episode(synthetic_dataset, monkeypatch):
    root, _ = synthetic_dataset
    ds = LeRobotV3Dataset(root)
    import intentionvla.data.lerobot_v3 as lv3

    calls = []
    real = lv3.decode_video
    monkeypatch.setattr(lv3, "decode_video", lambda *a, **k: calls.append(a[0]) or real(*a, **k))
    for i in (3, 0, 8, 1):
        ds.frame(0, i)
    assert len(calls) == 2  # front + wrist, decoded once for the whole episode
    ds.frame(2, 0)
    assert len(calls) == 4
