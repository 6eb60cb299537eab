"""Bad input gets a precise error: missing/corrupt datasets, wrong versions, bad episodes."""
from __future__ import annotations

import json

import numpy as np
import pytest

from intentionvla.data.lerobot_v3 import LeRobotV3Dataset, LeRobotV3Writer


def _writer(root):
    return LeRobotV3Writer(root, fps=10, cameras=("front",), image_shape=(64, 80))


def test_missing_dataset(tmp_path):
    with pytest.raises(FileNotFoundError, match="dataset folder not found"):
        LeRobotV3Dataset(tmp_path / "nope")
    with pytest.raises(FileNotFoundError, match="meta/info.json"):
        LeRobotV3Dataset(tmp_path)


def test_wrong_version_and_corrupt_meta(synthetic_dataset):
    root, _ = synthetic_dataset
    info_path = root / "meta/info.json"
    info = json.loads(info_path.read_text())
    info_path.write_text(json.dumps(info | {"codebase_version": "v2.1"}))
    with pytest.raises(ValueError, match="codebase_version is 'v2.1'"):
        LeRobotV3Dataset(root)
    info_path.write_text("{ not json")
    with pytest.raises(ValueError, match="info.json is not valid JSON"):
        LeRobotV3Dataset(root)
    info_path.write_text(json.dumps(info))
    (root / "meta/episodes/chunk-000/file-000.parquet").write_bytes(b"PAR1 garbage")
    with pytest.raises(ValueError, match="corrupt parquet file"):
        LeRobotV3Dataset(root)


def test_corrupt_or_missing_episode_files(synthetic_dataset):
    root, _ = synthetic_dataset
    data = root / "data/chunk-000/file-001.parquet"
    data.write_bytes(data.read_bytes()[:100])
    ds = LeRobotV3Dataset(root)
    with pytest.raises(ValueError, match="corrupt parquet file .*file-001"):
        ds.episode_frames(1)
    (root / "videos/observation.images.front/chunk-000/file-002.mp4").unlink()
    with pytest.raises(FileNotFoundError, match="file-002.mp4"):
        ds.episode_video(2, "front")
    with pytest.raises(KeyError, match="no camera 'top'"):
        ds.episode_video(0, "top")
    with pytest.raises(IndexError, match="episode 3 out of range"):
        ds.episode_meta(3)
    with pytest.raises(IndexError, match="frame 9 out of range"):
        ds.frame(0, 9)


@pytest.mark.parametrize(
    ("mutate", "message"),
    [
        (lambda ep: ep["frames"].update(action=np.zeros((12, 6), np.float32)), r"'action': expected shape \(T, 7\)"),
        (lambda ep: ep["frames"].pop("observation.joints"), r"missing features \['observation.joints'\]"),
        (lambda ep: ep["frames"].update(extra=np.zeros((12, 1))), r"unexpected features \['extra'\]"),
        (lambda ep: ep["frames"].update(action=np.zeros((11, 7), np.float32)), "has 11 frames"),
        (lambda ep: ep["frames"]["action"].__setitem__((0, 0), np.nan), "'action' has non-finite"),
        (lambda ep: ep["frames"]["observation.gt_boxes"].__setitem__((0, 0, 0), np.inf), "gt_boxes' has infinite"),
        (lambda ep: ep["videos"].update(front=ep["videos"]["front"][:, :32]), r"expected uint8 array of shape \(12, 64, 80, 3\)"),
        (lambda ep: ep["videos"].update(front=ep["videos"]["front"].astype(np.float32)), "expected uint8"),
        (lambda ep: ep["videos"].update(wrist=ep["videos"]["front"]), "expected cameras"),
        (lambda ep: ep["meta"].pop("seed"), r"missing keys \['seed'\]"),
        (lambda ep: ep["meta"].update(seed="3"), "'seed' must be"),
        (lambda ep: ep["meta"].update(object_names=[str(i) for i in range(7)]), "7 object names but gt_boxes has 6"),
    ],
)
def test_add_episode_rejects_bad_episodes(tmp_path, make_episode, mutate, message):
    ep = make_episode(0, length=12)
    mutate(ep)
    with _writer(tmp_path / "ds") as writer:
        with pytest.raises(ValueError, match=message):
            writer.add_episode(ep["frames"], ep["videos"], ep["meta"])
        assert writer.num_episodes == 0
    assert not list((tmp_path / "ds").rglob("*.parquet"))  # nothing half-written


def test_resume_refuses_a_different_layout_and_a_second_writer(synthetic_dataset):
    root, _ = synthetic_dataset
    with pytest.raises(ValueError, match="recorded with fps=10"):
        LeRobotV3Writer(root, fps=5, cameras=("front", "wrist"), image_shape=(64, 80))
    with pytest.raises(ValueError, match="features"):
        LeRobotV3Writer(root, fps=10, cameras=("front",), image_shape=(64, 80))
    with LeRobotV3Writer(root, fps=10, cameras=("front", "wrist"), image_shape=(64, 80)) as writer:
        assert writer.num_episodes == 3
        with pytest.raises(RuntimeError, match="another writer"):
            LeRobotV3Writer(root, fps=10, cameras=("front", "wrist"), image_shape=(64, 80))
