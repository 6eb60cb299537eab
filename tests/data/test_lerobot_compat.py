"""The format is real: lerobot's own LeRobotDataset loads what we write.

Needs lerobot 0.4.4 (--no-deps), datasets and torchcodec (see scripts/setup.sh); skipped
with the reason when they are not installed. Runs lerobot in a subprocess (see
lerobot_load.py for the test-only torchvision stand-in it may need).
"""
from __future__ import annotations

import numpy as np
import pytest

from intentionvla.data.lerobot_v3 import LeRobotV3Dataset


def test_lerobot_dataset_loads_and_decodes_our_files(synthetic_dataset, tmp_path, lerobot_loader):
    root, episodes = synthetic_dataset  # lengths 9, 12, 7
    indices = [0, 9 + 5, 9 + 12 + 6]  # (episode, frame) = (0, 0), (1, 5), (2, 6)
    out = tmp_path / "lerobot_out"
    result = lerobot_loader(root, out, indices)

    assert (result["len"], result["num_episodes"], result["fps"], result["total_tasks"]) == (28, 3, 10, 2)
    assert result["video_keys"] == ["observation.images.front", "observation.images.wrist"]
    assert {"action", "observation.state", "observation.images.front"} <= set(result["stats_keys"])
    ours = LeRobotV3Dataset(root)
    for n, (e, i) in enumerate([(0, 0), (1, 5), (2, 6)]):
        item = result["items"][n]
        assert (item["episode_index"], item["frame_index"]) == (e, i)
        assert item["task"] == episodes[e]["meta"]["instruction"]
        assert item["timestamp"] == pytest.approx(i / 10)
        load = lambda key: np.load(out / f"{n}.{key}.npy", allow_pickle=False)  # noqa: E731
        for key in ("observation.state", "observation.joints", "action", "observation.gt_boxes"):
            np.testing.assert_array_equal(load(key), episodes[e]["frames"][key][i])
        for cam in ("front", "wrist"):
            image = load(f"observation.images.{cam}")  # (3, H, W) float in [0, 1]
            assert image.shape == (3, 64, 80)
            theirs = np.rint(image.transpose(1, 2, 0) * 255).astype(int)
            np.testing.assert_array_equal(theirs, ours.episode_video(e, cam)[i])  # same decoded frame
    chunk = np.load(out / "chunk.action.npy", allow_pickle=False)
    assert chunk.shape == (4, 7) and result["chunk_pad"] == [False, True, True, True]
    np.testing.assert_array_equal(chunk[0], episodes[0]["frames"]["action"][-1])
