"""Rung 1's input: frozen pretrained image features, computed once per dataset frame.

The encoder is frozen, so a frame's features never change during training: they are
computed once (pretrained MobileNetV2, model.vision) and cached beside the rung.

    camera frames (S, H, W, 3) uint8 --MobileNetV2 (frozen) up to block `layer`--> (S, C, h, w)
        --flatten--> image tokens (S, h*w, C) fp16
    layer 18 (the default, the whole trunk): C = 1280 at stride 32 (224 px: 7 x 7 = 49 tokens);
    layer 6: C = 32 at stride 8 (28 x 28); layer 13: C = 96 at stride 16 (14 x 14)
    the localizer head on layer 6: C = 128, block 6 with block 3 (stride 4) folded in (refines)

    <out>/vision-features.safetensors   "features" (S, T, C) fp16, "episode" (S,) int64;
                                         metadata: the fingerprint (dataset, camera, weights)

A cache whose fingerprint differs from the run's is recomputed (written atomically).
"""
from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch
from tqdm.auto import tqdm

from intentionvla.core.atomic import cached_tensors
from intentionvla.core.schema import CAMERA

BATCH = 64
FINAL_LAYER = 18  # MobileNetV2Features.features[18]: the 1280-channel map


def refines(layer: int) -> bool:
    """Does rung 1's localizer read the refined maps (model.object_poses.localizer.pose_maps, the
    policy's object_poses head)? On block 6, the block those maps build on."""
    from intentionvla.model.object_poses.localizer import POSE_MAP_LAYER

    return layer == POSE_MAP_LAYER


def image_tokens(encoder: torch.nn.Module, images: np.ndarray, layer: int = FINAL_LAYER,
                 refined: bool = False) -> torch.Tensor:
    """(B, H, W, 3) uint8 -> (B, T, C) float32 image tokens of a frozen encoder's block
    `layer` (`refined`: block 6 with block 3 folded in, model.object_poses.localizer.pose_maps)."""
    from intentionvla.model.object_poses.localizer import pose_maps

    with torch.no_grad():
        if refined:
            return pose_maps(encoder, images)  # (B, (S/8)^2, 128)
        fmap = encoder(images, upto=layer)  # (B, C, h, w)
    return fmap.flatten(2).transpose(1, 2)  # (B, h*w, C)


def encoder_fingerprint(encoder_name: str = "mobilenet_v2") -> str:
    from intentionvla.model.vision import MOBILENET_FILE

    return f"{encoder_name}:{Path(MOBILENET_FILE).name}"


def cached_image_tokens(dataset_root: str | Path, cache: str | Path, camera: str = CAMERA,
                        encoder_factory: Callable[[], torch.nn.Module] | None = None,
                        progress: bool = True, layer: int = FINAL_LAYER, refined: bool = False) -> torch.Tensor:
    """Image tokens of every frame of a LeRobot v3.0 dataset, in episode then frame order:
    (S, T, C) fp16 (the cache at `cache` when its fingerprint matches)."""
    from intentionvla.data.lerobot_v3 import LeRobotV3Dataset
    from intentionvla.model.vision import pretrained_mobilenet_v2
    from intentionvla.train.data import dataset_fingerprint

    ds = LeRobotV3Dataset(dataset_root)
    if camera not in ds.camera_keys:
        raise KeyError(f"no camera {camera!r} in the dataset {dataset_root} (it has {ds.camera_keys}); "
                       f"the vision rung reads that camera")
    fingerprint = json.dumps({"dataset": dataset_fingerprint(dataset_root), "camera": camera,
                              "encoder": encoder_fingerprint(), "layer": layer,
                              **({"refined": True} if refined else {})},  # earlier caches stay valid
                             sort_keys=True)

    def compute() -> dict[str, torch.Tensor]:
        encoder = (encoder_factory or pretrained_mobilenet_v2)()
        tokens, episodes = [], []
        bar = tqdm(total=ds.num_frames, desc="frozen image features", unit="frame", disable=not progress)
        for e in range(ds.num_episodes):
            video = ds.episode_video(e, camera)  # (T, H, W, 3) uint8
            for start in range(0, len(video), BATCH):
                tokens.append(image_tokens(encoder, video[start:start + BATCH], layer, refined).to(torch.float16))
                bar.update(len(video[start:start + BATCH]))
            episodes.append(torch.full((len(video),), e, dtype=torch.int64))
        bar.close()
        return {"features": torch.cat(tokens), "episode": torch.cat(episodes)}

    return cached_tensors(cache, fingerprint, compute)["features"]
