"""Robustness of the dataset reader (issue 12, item 5): corruption is detected, never read
as data (64 random bytes in a data parquet used to pass annotate / train / infer with
joint values of 1e37), info.json's path templates stay inside the dataset and are plain
fields, and malformed info.json fields are clear errors."""
from __future__ import annotations

import json

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from intentionvla.data.lerobot_v3 import LeRobotV3Dataset

DATA_FILE = "data/chunk-000/file-001.parquet"  # episode 1 (12 frames)


def _read_all(root) -> None:
    ds = LeRobotV3Dataset(root)
    for e in range(ds.num_episodes):
        ds.episode_frames(e)


def test_random_bytes_in_a_data_file_are_detected(write_dataset, tmp_path):
    # 300 frames of random floats: snappy keeps them as literals, so without page checksums
    # every one of these corruptions decoded "fine" into garbage values.
    root = tmp_path / "ds"
    write_dataset(root, [0, 1], lengths={0: 9, 1: 300})
    path = root / DATA_FILE
    original = path.read_bytes()
    for seed in range(8):
        data = bytearray(original)
        rng = np.random.default_rng(seed)
        at = int(rng.integers(len(data) // 4, 3 * len(data) // 4))  # the middle: pages, not the footer
        data[at : at + 64] = rng.integers(0, 256, 64, dtype=np.uint8).tobytes()
        path.write_bytes(bytes(data))
        with pytest.raises(ValueError, match="corrupt"):
            _read_all(root)
    path.write_bytes(original)
    _read_all(root)


def test_values_outside_the_recorded_stats_are_detected_without_checksums(synthetic_dataset):
    root, _ = synthetic_dataset
    path = root / DATA_FILE
    table = pq.read_table(path)
    joints = table["observation.joints"].to_pylist()
    joints[5][2] = 1.5e37
    column = table.schema.get_field_index("observation.joints")
    table = table.set_column(column, "observation.joints", pa.array(joints, type=table.schema.field(column).type))
    pq.write_table(table, path)  # a writer without page checksums (e.g. lerobot's own)
    with pytest.raises(ValueError, match=r"episode 1 frame 5: observation.joints .* the file is corrupt"):
        _read_all(root)


@pytest.mark.parametrize("key, template, words", [
    ("data_path", "/etc/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet", "relative path"),
    ("data_path", "../outside/file-{file_index:03d}.parquet", "relative path"),
    ("data_path", "data/{chunk_index.__class__}/file-{file_index:03d}.parquet", "__class__"),
    ("data_path", "data/{chunk_index:{file_index.real}}.parquet", "relative path"),
    ("video_path", "videos/{video_key}/{episode_index}.mp4", "episode_index"),
    ("data_path", "data/{chunk_index", "not a valid template"),
])
def test_path_templates_are_confined_to_the_dataset(synthetic_dataset, key, template, words):
    root, _ = synthetic_dataset
    info_path = root / "meta/info.json"
    info = json.loads(info_path.read_text())
    info_path.write_text(json.dumps(info | {key: template}))
    with pytest.raises(ValueError, match=words):
        LeRobotV3Dataset(root)


def test_a_video_key_cannot_leave_the_dataset(synthetic_dataset):
    root, _ = synthetic_dataset
    ds = LeRobotV3Dataset(root)
    with pytest.raises(ValueError, match="outside the dataset"):
        ds._file("video_path", video_key="../../../etc", chunk_index=0, file_index=0)


@pytest.mark.parametrize("change, words", [
    ({"features": ["observation.state"]}, "features must map each name"),
    ({"fps": "ten"}, "fps must be a positive number"),
    ({"fps": 0}, "fps must be a positive number"),
    ({"total_frames": -1}, "total_frames must be a non-negative integer"),
])
def test_malformed_info_fields_are_clear_errors(synthetic_dataset, change, words):
    root, _ = synthetic_dataset
    info_path = root / "meta/info.json"
    info_path.write_text(json.dumps(json.loads(info_path.read_text()) | change))
    with pytest.raises(ValueError, match=words):
        LeRobotV3Dataset(root)
