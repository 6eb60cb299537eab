"""Load a dataset with the real `lerobot.datasets.lerobot_dataset.LeRobotDataset` (local
root, no hub) and dump what it returns; run in a subprocess by test_lerobot_compat.py.

Usage: python lerobot_load.py DATASET_ROOT OUT_DIR INDEX [INDEX ...]
Writes OUT_DIR/result.json (or {"skip": reason}) and OUT_DIR/<key>.npy arrays.

Shim (test-only): lerobot 0.4.4 imports torchvision at module level, for the PNG image
transform (`hf_transform_to_torch`, image features only) and its "pyav" video backend.
The CPU torch here cannot load torchvision, so if `import torchvision` fails an empty
stand-in module is registered. Our datasets store video features and are decoded with
lerobot's torchcodec backend, so no torchvision code would run anyway: the stand-in does
not change what is verified (lerobot's metadata parsing, parquet loading with its HF
features, episode indexing, delta timestamps and video decoding with timestamp checks).
It lives only in this subprocess.
"""
from __future__ import annotations

import importlib.machinery
import importlib.util
import json
import sys
import types
from pathlib import Path

import numpy as np


def _stub_torchvision() -> None:
    try:
        import torchvision  # noqa: F401
    except Exception:  # noqa: BLE001 - any failure to load the real one
        for name in [m for m in sys.modules if m == "torchvision" or m.startswith("torchvision.")]:
            del sys.modules[name]
        for name in ("torchvision", "torchvision.transforms"):
            module = types.ModuleType(name)
            module.__spec__ = importlib.machinery.ModuleSpec(name, None)
            sys.modules[name] = module
        sys.modules["torchvision"].transforms = sys.modules["torchvision.transforms"]


def main(root: str, out: str, indices: list[int]) -> None:
    out_dir = Path(out)
    out_dir.mkdir(parents=True, exist_ok=True)
    missing = [m for m in ("lerobot", "datasets", "torchcodec") if importlib.util.find_spec(m) is None]
    if missing:
        (out_dir / "result.json").write_text(json.dumps({"skip": f"not installed: {missing}"}))
        return
    _stub_torchvision()
    try:
        from lerobot.datasets.lerobot_dataset import LeRobotDataset
    except Exception as exc:  # noqa: BLE001
        (out_dir / "result.json").write_text(json.dumps({"skip": f"lerobot not importable: {exc!r}"}))
        return

    ds = LeRobotDataset("local/intentionvla", root=root, video_backend="torchcodec")
    result = {
        "len": len(ds), "num_episodes": ds.num_episodes, "fps": ds.fps,
        "video_keys": ds.meta.video_keys, "total_tasks": ds.meta.total_tasks,
        "stats_keys": sorted(ds.meta.stats), "items": [],
    }
    for n, idx in enumerate(indices):
        item = ds[idx]
        record = {"task": item["task"], "episode_index": int(item["episode_index"]),
                  "frame_index": int(item["frame_index"]), "timestamp": float(item["timestamp"])}
        for key, value in item.items():
            if hasattr(value, "numpy"):
                np.save(out_dir / f"{n}.{key}.npy", value.numpy(), allow_pickle=False)
        result["items"].append(record)
    # Action chunks the way policies ask for them (delta timestamps, padded at the end).
    chunked = LeRobotDataset("local/intentionvla", root=root, video_backend="torchcodec",
                             delta_timestamps={"action": [0.0, 0.1, 0.2, 0.3]})
    last = int(ds.meta.episodes[0]["dataset_to_index"]) - 1
    item = chunked[last]
    np.save(out_dir / "chunk.action.npy", item["action"].numpy(), allow_pickle=False)
    result["chunk_pad"] = item["action_is_pad"].tolist()
    (out_dir / "result.json").write_text(json.dumps(result))


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2], [int(i) for i in sys.argv[3:]])
