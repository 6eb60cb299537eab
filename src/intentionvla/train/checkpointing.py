"""Training checkpoints: the policy (through `intentionvla.model`'s save_policy) plus a
pickle-free `train_state/` for exact resume.

Layout of a checkpoint directory written here:

    <ckpt>/config.json, model.safetensors, tokenizer/processor files, normalization.json
    <ckpt>/train_state/
        trainer.json          step, data position, config of the run, RNG states of
                              python/numpy (JSON), scheduler state, optimizer layout
        tensors.safetensors   optimizer state tensors ("optim.<param>.<name>"),
                              torch CPU/CUDA RNG states ("rng.torch", "rng.cuda.<i>")

The whole directory is written by `save_policy` to a sibling temp dir (train_state/ is
added through its `write_extra` hook) and swapped in with `os.replace`, so a crash
mid-write leaves the previous checkpoint intact. Nothing is ever unpickled.
"""
from __future__ import annotations

import json
import os
import random
import shutil
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from safetensors.torch import load_file, save_file

TRAIN_STATE_DIR = "train_state"
TRAINER_JSON = "trainer.json"
TENSORS_FILE = "tensors.safetensors"
FORMAT_VERSION = 1


@dataclass
class TrainState:
    """Everything besides the model weights needed to continue a run exactly."""

    step: int
    data_position: int
    run_config: dict[str, Any]
    optimizer: dict[str, Any] | None = None
    scheduler: dict[str, Any] | None = None
    rng: dict[str, Any] = field(default_factory=dict)
    extra: dict[str, Any] = field(default_factory=dict)


# ----------------------------------------------------------------------------- RNG


def capture_rng() -> dict[str, Any]:
    """RNG states of python, numpy (legacy global) and torch (CPU + CUDA)."""
    np_state = np.random.get_state()
    state: dict[str, Any] = {
        "python": _to_jsonable(random.getstate()),
        "numpy": [np_state[0], np_state[1].tolist(), *[_to_jsonable(x) for x in np_state[2:]]],
        "torch": torch.get_rng_state(),
    }
    if torch.cuda.is_available():
        state["cuda"] = list(torch.cuda.get_rng_state_all())
    return state


def restore_rng(state: dict[str, Any]) -> None:
    """Inverse of `capture_rng`."""
    py = state["python"]
    random.setstate((py[0], tuple(py[1]), py[2]))
    np_state = state["numpy"]
    np.random.set_state((np_state[0], np.asarray(np_state[1], dtype=np.uint32), *np_state[2:]))
    torch.set_rng_state(state["torch"])
    if "cuda" in state and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])


# ---------------------------------------------------------------- optimizer state


def flatten_optimizer_state(
    optim_state: dict[str, Any], param_names: list[str]
) -> tuple[dict[str, torch.Tensor], dict[str, Any]]:
    """Split `optimizer.state_dict()` into tensors (keyed by parameter *name*) and a
    JSON index. Parameter ids in a state dict are positions in `param_names`."""
    tensors: dict[str, torch.Tensor] = {}
    index: dict[str, Any] = {"state": {}, "param_groups": []}
    for pid, per_param in optim_state["state"].items():
        name = param_names[int(pid)]
        entry: dict[str, Any] = {}
        for key, value in per_param.items():
            if isinstance(value, torch.Tensor):
                tensors[f"optim.{name}.{key}"] = value.detach().cpu().contiguous()
                entry[key] = {"tensor": f"optim.{name}.{key}"}
            else:
                entry[key] = {"value": _to_jsonable(value)}
        index["state"][name] = entry
    for group in optim_state["param_groups"]:
        group_json = {k: _to_jsonable(v) for k, v in group.items() if k != "params"}
        group_json["params"] = [param_names[int(p)] for p in group["params"]]
        index["param_groups"].append(group_json)
    return tensors, index


def unflatten_optimizer_state(
    tensors: dict[str, torch.Tensor], index: dict[str, Any], param_names: list[str]
) -> dict[str, Any]:
    """Inverse of `flatten_optimizer_state` for the same parameter order."""
    position = {name: i for i, name in enumerate(param_names)}
    missing = [n for g in index["param_groups"] for n in g["params"] if n not in position]
    if missing:
        raise ValueError(
            f"optimizer state in the checkpoint names parameters the model does not train: "
            f"{missing[:5]}{' ...' if len(missing) > 5 else ''} (did --lora/--train-vlm/"
            f"--train-queries change between runs?)"
        )
    state: dict[int, dict[str, Any]] = {}
    for name, entry in index["state"].items():
        state[position[name]] = {
            key: tensors[spec["tensor"]] if "tensor" in spec else spec["value"]
            for key, spec in entry.items()
        }
    groups = []
    for group in index["param_groups"]:
        restored = dict(group)
        if "betas" in restored:
            restored["betas"] = tuple(restored["betas"])
        restored["params"] = [position[n] for n in group["params"]]
        groups.append(restored)
    return {"state": state, "param_groups": groups}


# ------------------------------------------------------------------ save / load


def save_train_state(directory: Path, state: TrainState, param_names: list[str]) -> None:
    """Write `state` into `directory` (created; caller makes it atomic)."""
    directory.mkdir(parents=True, exist_ok=True)
    tensors: dict[str, torch.Tensor] = {"rng.torch": state.rng["torch"]}
    for i, cuda_state in enumerate(state.rng.get("cuda", [])):
        tensors[f"rng.cuda.{i}"] = cuda_state
    optimizer_index = None
    if state.optimizer is not None:
        optim_tensors, optimizer_index = flatten_optimizer_state(state.optimizer, param_names)
        tensors.update(optim_tensors)
    meta = {
        "format_version": FORMAT_VERSION,
        "step": state.step,
        "data_position": state.data_position,
        "run_config": state.run_config,
        "param_names": param_names,
        "optimizer": optimizer_index,
        "scheduler": _to_jsonable(state.scheduler),
        "rng": {"python": state.rng["python"], "numpy": state.rng["numpy"],
                "num_cuda": len(state.rng.get("cuda", []))},
        "extra": _to_jsonable(state.extra),
    }
    save_file(tensors, str(directory / TENSORS_FILE))
    (directory / TRAINER_JSON).write_text(json.dumps(meta, indent=1))


def load_train_state(checkpoint: str | os.PathLike, param_names: list[str]) -> TrainState:
    """Read `<checkpoint>/train_state/` written by `save_train_state`."""
    directory = Path(checkpoint) / TRAIN_STATE_DIR
    meta_path, tensor_path = directory / TRAINER_JSON, directory / TENSORS_FILE
    if not meta_path.is_file() or not tensor_path.is_file():
        raise FileNotFoundError(
            f"cannot resume: {directory} has no {TRAINER_JSON} / {TENSORS_FILE} "
            f"(was this checkpoint written by `intentionvla train`?)"
        )
    try:
        meta = json.loads(meta_path.read_text())
    except json.JSONDecodeError as exc:
        raise ValueError(f"cannot resume: {meta_path} is not valid JSON ({exc})") from exc
    if meta.get("format_version") != FORMAT_VERSION:
        raise ValueError(
            f"cannot resume: {meta_path} has format_version {meta.get('format_version')!r}, "
            f"this code reads {FORMAT_VERSION}"
        )
    try:
        tensors = load_file(str(tensor_path))
    except Exception as exc:  # safetensors raises its own error types
        raise ValueError(f"cannot resume: {tensor_path} is not a valid safetensors file ({exc})") from exc
    rng = {"python": meta["rng"]["python"], "numpy": meta["rng"]["numpy"],
           "torch": tensors["rng.torch"]}
    if meta["rng"]["num_cuda"]:
        rng["cuda"] = [tensors[f"rng.cuda.{i}"] for i in range(meta["rng"]["num_cuda"])]
    optimizer = None
    if meta["optimizer"] is not None:
        optimizer = unflatten_optimizer_state(tensors, meta["optimizer"], param_names)
    return TrainState(
        step=int(meta["step"]),
        data_position=int(meta["data_position"]),
        run_config=meta["run_config"],
        optimizer=optimizer,
        scheduler=meta["scheduler"],
        rng=rng,
        extra=meta["extra"],
    )


def has_train_state(checkpoint: str | os.PathLike) -> bool:
    return (Path(checkpoint) / TRAIN_STATE_DIR / TRAINER_JSON).is_file()


def carry_over(old_checkpoint: Path, new_dir: Path, names: list[str]) -> None:
    """Hard-link (copy where linking fails) `names` (files or folders, e.g. the stage-2
    feature cache) from the checkpoint being replaced into its replacement."""
    for name in names:
        src = old_checkpoint / name
        if not src.exists() or (new_dir / name).exists():
            continue
        if src.is_dir():
            shutil.copytree(src, new_dir / name, copy_function=_link_or_copy)
        else:
            _link_or_copy(src, new_dir / name)


def _link_or_copy(src, dst) -> None:
    try:
        os.link(src, dst)
    except OSError:
        shutil.copy2(src, dst)


def recover_interrupted_swap(target: str | os.PathLike) -> None:
    """If a crash hit between the two renames of the atomic checkpoint swap
    (`model.checkpoint.save_policy`: target -> .target.old-PID, tmp -> target), put the
    previous checkpoint back."""
    target = Path(target)
    if target.exists():
        return
    olds = sorted(target.parent.glob(f".{target.name}.old-*"), key=lambda p: p.stat().st_mtime)
    if olds:
        os.replace(olds[-1], target)


def _to_jsonable(value: Any) -> Any:
    if isinstance(value, dict):
        return {str(k): _to_jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_to_jsonable(v) for v in value]
    if isinstance(value, torch.Tensor):
        return value.item() if value.numel() == 1 else value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    raise ValueError(f"cannot store {type(value).__name__} in a JSON train state: {value!r}")
