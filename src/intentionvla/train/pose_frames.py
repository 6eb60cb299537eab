"""The object_poses localizer refined on the policy's own rollouts (DAgger for the pose head).

Stage 2 trains the localizer on the demonstrations' frames, where the gripper is always on
its way to, over, or holding the target. In closed loop the policy's arm is elsewhere (a
grasp a centimetre off, an empty closing, a re-grasp), and the estimates drift there: on
the static hand, section 15's policy is 9 of 20 with its own estimates and 16 of 20 with
the true poses in their place (docs/results.md, section 28). The simulator knows the true
poses of every frame, so the policy's own rollouts are labelled for free:

    eval.pose_frames.collect_pose_frames(...)
        the policy's rollouts, every k-th control step's frozen pose maps, state, true
        poses and objects -> one rollout-frames file (data.pose_frames)
    refine_localizer(LocalizerConfig)
        fine-tune only the localizer on the demonstrations' frames and those rollout frames
        (a share of each batch) -> a policy checkpoint, everything else unchanged

Collect on seeds and suites the evaluation does not use (the defaults: the in-distribution
suites at seed 1; eval uses seed 0).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from intentionvla.core.run_config import command_line, resolved
from intentionvla.data.pose_frames import read_pose_frames

from .checkpointing import has_train_state
from .data import SampleOrder, Stage2Dataset, dataset_fingerprint
from .feature_cache import CACHE_DIR, build_or_load_pose_maps, checkpoint_fingerprint
from .loop import LoopConfig, LoopResult, check_out, finished_run, make_accelerator, run_training


def load_pose_frames(path: str | Path, objects: tuple[str, ...], calibration: dict) -> dict[str, torch.Tensor]:
    """A rollout-frames file (data.pose_frames) -> its tensors + "pixels" (n, 2, 2), checked
    against the head's objects and the training data's camera."""
    from intentionvla.model.object_poses import image_positions

    tensors, summary, theirs = read_pose_frames(path)
    if summary.get("stand_ins"):
        raise ValueError(f"{path} labels {sorted(summary['stand_ins'])} as objects they are not (a diagnosis "
                         f"file, benchmarks/localizer_error.py): it is not training data")
    if tuple(summary["objects"]) != tuple(objects):
        raise ValueError(f"{path} indexes the objects {summary['objects']}; this localizer's are {list(objects)}")
    if not _same_camera(theirs, calibration):
        raise ValueError(f"{path} was recorded with another camera than the training dataset's")
    tensors["pixels"] = torch.from_numpy(image_positions(tensors["env_state"].numpy(), calibration).astype(np.float32))
    return tensors


@dataclass
class LocalizerConfig(LoopConfig):
    """Fine-tune an object_poses policy's localizer on the demonstrations and its own rollouts."""

    policy: str = ""  # the object_poses policy checkpoint to refine (required)
    dataset: str = ""  # the annotated dataset its stage 2 trained on (required)
    frames: list[str] = field(default_factory=list)  # rollout-frames files (`intentionvla train collect-poses`)
    frames_share: float = 0.5  # of each batch, drawn from the rollout frames
    steps: int = 1200
    batch_size: int = 64
    lr: float = 2e-4
    weight_decay: float = 0.01
    warmup_steps: int = 100
    # "per-object": first split a joint readout (each object's height and yaw from its own
    # features; model.localizer.ObjectLocalizer.split_readout); "": keep the policy's
    readout: str = ""

    def run_config(self) -> dict[str, Any]:
        keep = ("policy", "frames", "frames_share", "seed", "batch_size", "grad_accum", "readout")
        return {"stage": "localizer", **{k: getattr(self, k) for k in keep}}


class LocalizerObjective(nn.Module):
    """forward(batch) -> the localizer's loss told the true objects (model.localizer)."""

    def __init__(self, head) -> None:
        super().__init__()
        self.head = head

    @staticmethod
    def loss_weight(batch: dict[str, torch.Tensor]) -> int:
        return int(batch["maps"].shape[0])

    def forward(self, batch: dict[str, torch.Tensor]) -> torch.Tensor:
        return self.head.localizer.loss(batch["maps"].float(), batch["raw_state"], self.head.selector(batch["objects"]),
                                        batch["env_state"], batch["pixels"])


def refine_localizer(cfg: LocalizerConfig) -> LoopResult:
    """Fine-tune `cfg.policy`'s localizer and write the policy to `cfg.out`."""
    from intentionvla.model import load_policy, save_policy

    from .stage2 import object_pose_labels

    if not (cfg.policy and cfg.dataset and cfg.frames):
        raise ValueError("--policy, --dataset and --frames are required")
    if not 0.0 <= cfg.frames_share <= 1.0:
        raise ValueError(f"--frames-share is a share of each batch, in [0, 1]; got {cfg.frames_share}")
    if cfg.readout not in ("", "per-object"):
        raise ValueError(f"--readout is 'per-object' (split the policy's joint readout) or '' (keep it), got {cfg.readout!r}")
    check_out(cfg, cfg.run_config(), (CACHE_DIR,), dataset=cfg.dataset)
    done = finished_run(cfg, cfg.run_config())
    if done is not None:
        return done
    accelerator = make_accelerator(cfg.mixed_precision)
    resuming = cfg.resume and has_train_state(Path(cfg.out))
    loaded = load_policy(cfg.out if resuming else cfg.policy, device=accelerator.device)
    policy, pcfg = loaded.policy, loaded.policy.config
    head = policy.object_poses
    if head is None:
        raise ValueError(f"{cfg.policy} was built without object_poses: it has no localizer to refine")
    if cfg.readout and pcfg.pose_readout != cfg.readout:  # a resumed run was split already
        head.localizer.split_readout()
        pcfg.pose_readout = cfg.readout
    demos = Stage2Dataset.from_dataset(cfg.dataset, pcfg.policy_type, pcfg.chunk_size, loaded.normalizer,
                                       pcfg.camera, pcfg.use_state, pcfg.action_space)
    labels, calibration = object_pose_labels(demos, head)
    labels.pop("pose_condition")
    rollouts = [load_pose_frames(f, head.objects, calibration) for f in cfg.frames]  # checked before the caching
    fingerprint = {"policy": checkpoint_fingerprint(cfg.policy), "dataset": dataset_fingerprint(cfg.dataset)}
    labels["maps"] = build_or_load_pose_maps(Path(cfg.out) / CACHE_DIR, fingerprint, head, demos,
                                             progress=cfg.progress)
    parts = [labels, *rollouts]
    data = {k: torch.cat([p[k] for p in parts]) for k in labels}  # demonstrations first
    n_demo, n_frames = len(demos), int(data["maps"].shape[0]) - len(demos)
    weights = np.concatenate([np.full(n_demo, (1 - cfg.frames_share) / n_demo),
                              np.full(n_frames, cfg.frames_share / max(n_frames, 1))])

    policy.requires_grad_(False)
    head.localizer.requires_grad_(True)
    named = [(n, p) for n, p in policy.named_parameters() if p.requires_grad]
    device = accelerator.device

    def make_batch(indices: np.ndarray) -> dict[str, torch.Tensor]:
        idx = torch.from_numpy(indices)
        return {k: v[idx].to(device) for k, v in data.items()}

    extra = {**loaded.extra, "stage": "localizer", "init": str(cfg.policy),
             "localizer": {"train": resolved(cfg), "demo_frames": n_demo, "rollout_frames": n_frames},
             "command": command_line("intentionvla train localizer", cfg)}
    extra.pop("train", None)  # the stage-2 config it came from: `train resume` must not rerun stage 2 here

    def save_checkpoint(path: Path, write_extra) -> None:
        save_policy(policy, path, loaded.normalizer, extra, write_extra)

    head.localizer.train()
    return run_training(config=cfg, objective=LocalizerObjective(head), named_params=named,
                        order=SampleOrder(len(weights), cfg.seed, weights), make_batch=make_batch,
                        save_checkpoint=save_checkpoint, run_config=cfg.run_config(), accelerator=accelerator,
                        carry=(CACHE_DIR,))


def _same_camera(a: dict, b: dict) -> bool:
    """Two calibrations of one camera pose and field of view (at any image size)."""
    def unit_k(c: dict) -> np.ndarray:
        return np.asarray(c["K"], dtype=np.float64)[:2] / np.array([[c["width"]], [c["height"]]], dtype=np.float64)

    return all(np.allclose(np.asarray(a[k]), np.asarray(b[k]), atol=1e-5) for k in ("R", "t")) and np.allclose(
        unit_k(a), unit_k(b), atol=1e-5)

