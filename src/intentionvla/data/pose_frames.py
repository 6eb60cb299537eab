"""The rollout-frames file: a policy's own rollouts (or the scripted expert's grounding
scenes), labelled with the simulator's true poses, for refining its object_poses localizer
(eval.pose_frames writes it, train.pose_head reads it).

    <file>.safetensors   maps (n, T, 128) fp16   the frozen pose maps of each kept frame
                         raw_state (n, 7)        end-effector state
                         env_state (n, 10)       true poses (model.object_poses.ENV_STATE_NAMES)
                         objects (n, 2)          the target's and the placement's index among `objects`
    metadata             summary (JSON: policy, suites, trials, seed, every, rollouts, successes,
                         frames, objects; grounding scenes: the kinds as objects, and per scene
                         "episodes": its "instructions", "looks" (the pair's catalog names),
                         "objects" (their kinds), "scene" (every object's catalog name) and
                         "frames" (kept, in file order); "catalog": per catalog object its kind and
                         description, what training knows of the objects), calibration (JSON: the
                         camera's K, R, t, width, height)
"""
from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import torch
from safetensors import safe_open
from safetensors.torch import save_file

from intentionvla.core.atomic import atomic_path

FRAME_KEYS = ("maps", "raw_state", "env_state", "objects")


def write_pose_frames(path: str | Path, tensors: dict[str, torch.Tensor], summary: dict[str, Any],
                      calibration: dict[str, Any]) -> None:
    """Write the file atomically; `tensors` holds FRAME_KEYS, `calibration` the simulator's
    (its arrays stored as lists)."""
    missing = [k for k in FRAME_KEYS if k not in tensors]
    if missing:
        raise ValueError(f"rollout frames need {list(FRAME_KEYS)}; missing {missing}")
    with atomic_path(path) as tmp:
        save_file({k: tensors[k].contiguous() for k in FRAME_KEYS}, str(tmp),
                  metadata={"summary": json.dumps(summary), "calibration": json.dumps(calibration, default=_listed)})


def read_pose_frames(path: str | Path) -> tuple[dict[str, torch.Tensor], dict[str, Any], dict[str, Any]]:
    """-> (tensors, summary, calibration), or a clear error for a missing or foreign file."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path} not found: write it with `intentionvla train collect-poses`")
    with safe_open(str(path), framework="pt") as f:
        meta = f.metadata() or {}
        missing = [k for k in FRAME_KEYS if k not in f.keys()]
        if missing or "summary" not in meta or "calibration" not in meta:
            raise ValueError(f"{path} is not a rollout-frames file (missing {missing or 'its metadata'})")
        tensors = {k: f.get_tensor(k) for k in FRAME_KEYS}
    return tensors, json.loads(meta["summary"]), json.loads(meta["calibration"])


def _listed(value: Any) -> list:
    """json.dumps's fallback for the calibration's numpy arrays."""
    if hasattr(value, "tolist"):
        return value.tolist()
    raise TypeError(f"cannot store {type(value).__name__} in a rollout-frames file's calibration")
