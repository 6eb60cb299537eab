"""Stage-2 feature cache: with the VLM frozen and the query states detached (the paper's
default), the VLM output for a sample never changes during stage 2, so it is computed once
and the action expert trains on the cache.

    <out>/feature_cache/cache.json              fingerprint, sizes, shard layout
    <out>/feature_cache/shard-00000.safetensors the condition (the DiT's "features" (n, N, D)
                                                fp32 query states, or pi0's "prefix_kv"
                                                (n, layers, 2, KVH, L, hd) bf16, "prefix_mask",
                                                "prefix_start"), "prompt_states" (n, D) fp32,
                                                "index" (n,) int64

pi0's prefix is kept in bfloat16: at 8 SmolLM2 layers it is about 0.5 MB a sample
(half of fp32's), the difference from fp32 keys and values is bfloat16 rounding.

Shards are written atomically one by one (a crash loses at most the shard in progress;
the next run computes only missing shards); with several processes rank r computes the
shards k with k % world == r. A cache whose fingerprint (init checkpoint, dataset,
reasoning, sample keys, the prompt state's pooling) differs from the run's is rebuilt.
"""
from __future__ import annotations

import hashlib
import json
import os
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import torch
from safetensors.torch import load_file, save_file
from tqdm.auto import tqdm

from intentionvla.core.atomic import atomic_path, cached_tensors, write_json
from intentionvla.model.backbone import ExpertPrefix

from .data import Stage2Dataset

CACHE_DIR = "feature_cache"
META_FILE = "cache.json"
LAYOUT = 2  # 2: shards hold the prompt states too (a cache of another layout is rebuilt)
PREFIX_DTYPE = torch.bfloat16  # pi0's cached keys and values


def checkpoint_fingerprint(path: str | os.PathLike) -> dict[str, Any]:
    """Identity of a policy checkpoint: hash of config.json + size/mtime of weight files."""
    path = Path(path)
    files = sorted(p for p in path.rglob("*.safetensors") if "train_state" not in p.parts
                   and "feature_cache" not in p.parts)
    h = hashlib.sha256((path / "config.json").read_bytes())
    for p in files:
        st = p.stat()
        h.update(f"{p.relative_to(path)}:{st.st_size}:{st.st_mtime_ns}".encode())
    return {"checkpoint": str(path.resolve()), "hash": h.hexdigest()}


def samples_fingerprint(dataset: Stage2Dataset) -> str:
    """Hash of the sample keys and their reasoning texts / instructions (cache rows)."""
    h = hashlib.sha256()
    for e, i in dataset.keys:
        text = "" if dataset.reasoning is None else dataset.reasoning[(e, i)]
        h.update(f"{e},{i},{dataset.frames.instruction(e)},{text}\n".encode())
    return h.hexdigest()


def build_or_load(directory: Path, fingerprint: dict[str, Any], policy, dataset: Stage2Dataset,
                  batch_size: int, accelerator, shard_size: int = 256, progress: bool = True
                  ) -> tuple[torch.Tensor | ExpertPrefix, torch.Tensor]:
    """The condition (query states (num_samples, N, D) fp32, or pi0's prefix) and the prompt
    states (num_samples, D) fp32 of every sample of `dataset` (policy.action_states), on CPU."""
    n = len(dataset)
    meta = {"layout": LAYOUT, "fingerprint": fingerprint, "num_samples": n, "shard_size": shard_size,
            "num_queries": policy.config.num_queries, "hidden_size": policy.backbone.hidden_size,
            "condition": "prefix" if policy.uses_prefix else "queries"}
    meta_path = directory / META_FILE
    if accelerator.is_main_process:
        if meta_path.is_file() and json.loads(meta_path.read_text()) != meta:
            shutil.rmtree(directory)  # stale: another init checkpoint / dataset / reasoning
        directory.mkdir(parents=True, exist_ok=True)
        if not meta_path.is_file():
            write_json(meta_path, meta)
    accelerator.wait_for_everyone()

    shards = range((n + shard_size - 1) // shard_size)
    mine = [k for k in shards if k % accelerator.num_processes == accelerator.process_index
            and not _shard_path(directory, k).is_file()]
    bar = tqdm(total=sum(min(shard_size, n - k * shard_size) for k in mine), desc="caching query features",
               disable=not (progress and accelerator.is_main_process) or not mine, dynamic_ncols=True)
    was_training = policy.training
    policy.eval()
    for k in mine:
        rows = list(range(k * shard_size, min(n, (k + 1) * shard_size)))
        feats, prompts = [], []
        for start in range(0, len(rows), batch_size):
            examples = [dataset[i] for i in rows[start : start + batch_size]]
            batch = policy.build_action_batch([x.image for x in examples], [x.instruction for x in examples],
                                              [x.reasoning for x in examples] if dataset.reasoning else None)
            with torch.no_grad(), accelerator.autocast():
                condition, prompt = policy.action_states(batch, grad=False)
            feats.append(condition.to("cpu", PREFIX_DTYPE) if isinstance(condition, ExpertPrefix) else condition.cpu())
            prompts.append(prompt.cpu())
            bar.update(len(examples))
        path = _shard_path(directory, k)
        with atomic_path(path) as tmp:
            save_file({**_condition_tensors(feats), "prompt_states": torch.cat(prompts).contiguous(),
                       "index": torch.tensor(rows)}, str(tmp))
    bar.close()
    policy.train(was_training)
    accelerator.wait_for_everyone()
    return load_features(directory, n)


def load_features(directory: Path, num_samples: int) -> tuple[torch.Tensor | ExpertPrefix, torch.Tensor]:
    """Concatenate the cache shards in sample order: (condition, prompt states (num_samples, D))."""
    parts, prompts, seen = [], [], 0
    for path in sorted(directory.glob("shard-*.safetensors")):
        shard = load_file(str(path))
        if int(shard["index"][0]) != seen:
            raise ValueError(f"feature cache {directory} has a gap before {path.name}; delete the folder")
        parts.append(shard["features"] if "features" in shard else
                     ExpertPrefix(shard["prefix_kv"], shard["prefix_mask"], shard["prefix_start"]))
        prompts.append(shard["prompt_states"])
        seen += len(shard["index"])
    if seen != num_samples:
        raise ValueError(f"feature cache {directory} holds {seen} samples, expected {num_samples}")
    condition = ExpertPrefix.cat(parts) if isinstance(parts[0], ExpertPrefix) else torch.cat(parts)
    return condition, torch.cat(prompts)


def _condition_tensors(parts: list[torch.Tensor | ExpertPrefix]) -> dict[str, torch.Tensor]:
    """One shard's conditions, concatenated, as safetensors entries."""
    if not isinstance(parts[0], ExpertPrefix):
        return {"features": torch.cat(parts).contiguous()}
    prefix = ExpertPrefix.cat(parts)
    return {"prefix_kv": prefix.kv.contiguous(), "prefix_mask": prefix.mask.contiguous(),
            "prefix_start": prefix.start.contiguous()}


def _shard_path(directory: Path, k: int) -> Path:
    return directory / f"shard-{k:05d}.safetensors"


POSE_MAPS_FILE = "pose-maps.safetensors"


def build_or_load_pose_maps(directory: Path, fingerprint: dict[str, Any], head, dataset: Stage2Dataset,
                            batch_size: int = 64, progress: bool = True) -> torch.Tensor:
    """object_poses: the frozen CNN maps (model.object_poses.localizer.GroundedPoses.maps) of every
    sample's image, (num_samples, T, 128) fp16 on CPU, cached in `directory` (rebuilt when
    the fingerprint differs; written atomically)."""
    from intentionvla.model.object_poses.localizer import POSE_MAPS_ID

    key = json.dumps({**fingerprint, "image_size": head.image_size, "maps": POSE_MAPS_ID}, sort_keys=True,
                     default=str)

    def compute() -> dict[str, torch.Tensor]:
        maps = []
        for start in tqdm(range(0, len(dataset), batch_size), desc="caching pose maps", disable=not progress,
                          dynamic_ncols=True):
            keys = dataset.keys[start:start + batch_size]
            images = np.stack([dataset.frames.image(e, i) for e, i in keys])  # (b, H, W, 3) uint8
            maps.append(head.maps(images).to(torch.float16).cpu())
        return {"maps": torch.cat(maps)}

    return cached_tensors(directory / POSE_MAPS_FILE, key, compute)["maps"]
