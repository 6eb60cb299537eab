"""Synthetic episodes for the data tests: smooth images (they compress well, so decoded
frames stay close to the originals) and random low-dimensional features."""
from __future__ import annotations

import json
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from intentionvla.data.lerobot_v3 import LeRobotV3Writer

IMAGE_SHAPE = (64, 80)
OBJECTS = ["phone", "hand", "marker", "rag", "charger"]


def synthetic_episode(seed: int, length: int = 12, cameras=("front",), instruction: str | None = None) -> dict:
    rng = np.random.default_rng(seed)
    h, w = IMAGE_SHAPE
    yy, xx = np.mgrid[0:h, 0:w]
    t = np.arange(length)[:, None, None, None]
    videos = {}
    for c, cam in enumerate(cameras):
        img = rng.uniform(40, 200, size=3) + 25 * np.sin((xx[..., None] + 3 * t + 10 * c) / 9.0) + 0.5 * yy[..., None]
        videos[cam] = np.clip(img, 0, 255).astype(np.uint8)  # (T, H, W, 3)
    boxes = np.full((length, 6, 4), np.nan, np.float32)
    boxes[:, : len(OBJECTS)] = rng.uniform(0, 60, size=(length, len(OBJECTS), 4))
    frames = {
        "observation.state": rng.normal(size=(length, 7)).astype(np.float32),
        "observation.joints": rng.normal(size=(length, 8)).astype(np.float32),
        "action": rng.normal(scale=0.01, size=(length, 7)).astype(np.float32),
        "observation.gt_boxes": boxes,
    }
    calib = {cam: {"camera": cam, "width": w, "height": h, "K": [[50.0, 0.0, w / 2], [0.0, 50.0, h / 2], [0.0, 0.0, 1.0]],
                   "R": np.eye(3).tolist(), "t": [0.0, 0.0, 1.0 + seed]} for cam in cameras}
    meta = {
        "task_id": "phone_on_hand",
        "instruction": instruction or f"My phone needs attention ({seed % 2}).",
        "instruction_kind": "intention",
        "target_object": "phone",
        "placement_object": "hand",
        "object_names": OBJECTS,
        "calibration": calib,
        "seed": seed,
    }
    return {"frames": frames, "videos": videos, "meta": meta}


def write_synthetic(root, seeds, cameras=("front",), lengths=None) -> list[dict]:
    """Write one synthetic episode per seed; return the episodes written."""
    episodes = [synthetic_episode(s, length=(lengths or {}).get(s, 8 + s % 5), cameras=cameras) for s in seeds]
    with LeRobotV3Writer(root, fps=10, cameras=cameras, image_shape=IMAGE_SHAPE) as writer:
        for ep in episodes:
            writer.add_episode(ep["frames"], ep["videos"], ep["meta"])
        writer.finalize()
    return episodes


@pytest.fixture
def make_episode() -> Callable[..., dict]:
    return synthetic_episode


@pytest.fixture
def synthetic_dataset(tmp_path):
    """(root, episodes): 3 episodes, two cameras, lengths 9, 12, 7."""
    root = tmp_path / "ds"
    episodes = write_synthetic(root, [0, 1, 2], cameras=("front", "wrist"), lengths={0: 9, 1: 12, 2: 7})
    return root, episodes


@pytest.fixture
def write_dataset() -> Callable[..., list[dict]]:
    return write_synthetic


def run_lerobot_loader(root, out: Path, indices: list[int]) -> dict:
    """Load `root` with lerobot's LeRobotDataset in a subprocess (lerobot_load.py); its
    result dict, arrays saved as out/<n>.<key>.npy. Skips the test if lerobot is missing."""
    script = Path(__file__).with_name("lerobot_load.py")
    proc = subprocess.run([sys.executable, str(script), str(root), str(out), *map(str, indices)],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    result = json.loads((out / "result.json").read_text())
    if "skip" in result:
        pytest.skip(f"lerobot LeRobotDataset unavailable ({result['skip']}); install it as scripts/setup.sh does")
    return result


@pytest.fixture
def lerobot_loader() -> Callable[..., dict]:
    return run_lerobot_loader
