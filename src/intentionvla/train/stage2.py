"""Stage 2: reasoning-guided action learning. The action expert's loss (the DiT's
diffusion MSE, pi0's flow matching) on action chunks given the image, instruction and
reasoning (compact for intentionvla, the chain for ecot, none for action-only and pi0).

Modes (what is trained; see docs/training.md):
    default          connector + DiT on cached query features (VLM frozen, query states
                     detached as in the paper; the VLM runs once per sample); pi0: its
                     expert on the cached prefix keys and values
    --train-queries  queries + connector + DiT; gradients reach the queries through the
                     frozen VLM, so the VLM runs every step (no cache)
    --train-vlm      VLM + queries + connector + DiT jointly (the paper's ablation; for pi0,
                     the VLM and its expert jointly, as pi0 itself trains)

    run_stage2(Stage2Config) -> LoopResult
"""
from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from intentionvla.model import load_policy, save_policy
from intentionvla.core.execution import execution_extra
from intentionvla.model.inputs import check_free_text

from .checkpointing import has_train_state
from .data import SampleOrder, Stage2Dataset, dataset_fingerprint
from intentionvla.core.run_config import command_line

from .feature_cache import (CACHE_DIR, build_or_load, build_or_load_pose_maps, checkpoint_fingerprint,
                            samples_fingerprint)
from .loop import LoopConfig, LoopResult, begin_run, make_accelerator, one_writer, run_training
from .normalization import dataset_normalizer
from .pose_head import dataset_catalog, demo_scene_labels, fit_namer, fit_presence, object_pose_labels, object_table

# Checkpoint facts that stage 2 carries over from its stage-1 init (the reasoning grammar, or
# the free reasoning's vocabulary).
INHERITED_EXTRA = ("reasoning_objects", "reasoning_grammar", "reasoning_vocabulary")


@dataclass
class Stage2Config(LoopConfig):
    """Stage 2, action learning: diffusion on the query features, the VLM frozen (docs/training.md)."""

    dataset: str = ""  # annotated LeRobot v3.0 dataset dir (required)
    init: str = ""  # the stage-1 checkpoint (required)
    train_vlm: bool = False  # ablation: train the VLM and the action expert jointly
    train_queries: bool = False  # train the queries through the frozen VLM (no feature cache)
    n_noise_samples: int = 1  # noise draws per VLM feature per step (CogACT style)
    cache_batch_size: int = 16  # batch size of the feature-caching pass
    camera: str | None = None  # None: the stage-1 checkpoint's (PolicyConfig.camera); another one is an error
    frame_stride: int = 1  # train on every k-th frame of each episode (1: all; the caches cost k times less)
    # object_poses: "text" names the objects from the instruction by a sentence encoder
    # (model.object_poses.namer), fitted here before the first step on the dataset's instructions (each
    # object its own kind), with its presence head on the cached pose maps (no grounding
    # frames); "reasoning": the pair the policy's own reasoning names, decoded at inference
    # and the annotation's in training (no module to fit); "": the VLM's classifier over the
    # prompt's states (PolicyConfig.pose.namer "vlm")
    namer: str = ""
    text_encoder: str = ""  # with namer "text": the sentence encoder's folder ("": all-MiniLM-L6-v2 from its wheel)
    # object_poses: where the head's pose labels come from: "annotation", the annotation
    # sidecar's object poses read from the robot state in hindsight (any LeRobot dataset);
    # "environment_state", the simulator's true poses (observation.environment_state)
    pose_labels: str = "annotation"
    # actions to execute from each chunk before the next call, recorded in the checkpoint
    # (extra.execution; at most the chunk): eval, serve and sim rollout execute that many
    # unless told otherwise. 8 of 16: the demo's and the ladder's recipe
    steps_per_chunk: int = 8

    @property
    def cached(self) -> bool:
        return not (self.train_vlm or self.train_queries)

    def run_config(self) -> dict[str, Any]:
        keep = ("train_vlm", "train_queries", "n_noise_samples", "seed", "batch_size", "grad_accum", "frame_stride")
        # set only when given, so runs from before them resume
        optional = {k: getattr(self, k) for k in ("namer", "text_encoder") if getattr(self, k)}
        if self.pose_labels != "environment_state":  # runs from before the option read the true poses
            optional["pose_labels"] = self.pose_labels
        return {"stage": 2, **{k: getattr(self, k) for k in keep}, **optional}


class DiffusionObjective(nn.Module):
    """forward(batch) -> diffusion MSE. `batch` holds "actions" (B, H, A), optional
    "state" (B, S), and either cached "features" (B, N, D) + "prompt_states" (B, D) or
    "vlm" (action inputs);
    with object_poses also "pose_maps", "raw_state", "env_state", "pixels",
    "pose_condition" and "objects" (object_pose_labels), and the head's loss is added."""

    def __init__(self, policy, n_noise_samples: int = 1, backbone_frozen: bool = True):
        super().__init__()
        self.policy, self.n_noise_samples = policy, n_noise_samples
        self.backbone_frozen = backbone_frozen

    def train(self, mode: bool = True) -> "DiffusionObjective":
        super().train(mode)
        if self.backbone_frozen:
            self.policy.backbone.eval()  # a frozen VLM always runs as at inference
        return self

    @staticmethod
    def loss_weight(batch: dict[str, Any]) -> int:
        return int(batch["actions"].shape[0])

    def forward(self, batch: dict[str, Any]) -> torch.Tensor:
        feats, prompt = batch.get("features"), batch.get("prompt_states")
        if feats is None:
            feats, prompt = self.policy.action_states(batch["vlm"], grad=True)  # (B, N, D), (B, D)
        head = self.policy.object_poses
        if head is None:
            return self.policy.action_loss(feats, batch["actions"], self.n_noise_samples, batch.get("state"))
        # the DiT reads the labelled poses' tokens (teacher forcing); the localizer learns to estimate them
        tokens = head.tokens(batch["pose_condition"])  # (B, 25) -> (B, N, D_diff)
        loss = self.policy.action_loss(feats, batch["actions"], self.n_noise_samples, batch.get("state"),
                                       pose_tokens=tokens)
        return loss + head.loss(batch["pose_maps"].float(), self.policy.selector_states(prompt),
                                batch["raw_state"], batch["env_state"], batch["pixels"], batch["objects"])


def select_trainable(policy, train_vlm: bool, train_queries: bool) -> list[tuple[str, nn.Parameter]]:
    """Freeze the policy, then unfreeze the action expert (+ queries, + backbone)."""
    policy.requires_grad_(False)
    policy.action_expert.requires_grad_(True)
    if policy.object_poses is not None:
        policy.object_poses.requires_grad_(True)
        policy.object_poses.trunk.requires_grad_(False)  # ImageNet's, frozen
        if policy.object_poses.namer is not None:  # fitted before the loop (train.pose_head)
            policy.object_poses.namer.requires_grad_(False)
            policy.object_poses.presence.requires_grad_(False)
    if policy.queries is not None:  # pi0's expert has none
        policy.queries.requires_grad_(train_vlm or train_queries)
    if train_vlm:
        backbone = policy.backbone
        for name, p in backbone.named_parameters():  # frozen parts (the composite's CNN) stay frozen
            p.requires_grad_(not name.startswith(backbone.frozen_prefixes))
    else:
        policy.backbone.eval()
    return [(n, p) for n, p in policy.named_parameters() if p.requires_grad]


@one_writer
def run_stage2(cfg: Stage2Config, dataset: Stage2Dataset | None = None, normalizer=None,
               accelerator=None) -> LoopResult:
    """Train stage 2 from `cfg.init` and write the checkpoint to `cfg.out`. `dataset` and
    `normalizer` override reading `cfg.dataset` (tests, in-memory data)."""
    if not cfg.init:
        raise ValueError("--init (a stage-1 checkpoint) is required")
    if cfg.n_noise_samples < 1 or cfg.cache_batch_size < 1:
        raise ValueError("--n-noise-samples and --cache-batch-size must be >= 1")
    if cfg.steps_per_chunk < 1:
        raise ValueError(f"--steps-per-chunk must be >= 1, got {cfg.steps_per_chunk}")
    if cfg.namer not in ("", "text", "reasoning"):
        raise ValueError(f"--namer is 'reasoning' (the pair the policy's decoded reasoning names), 'text' (a "
                         f"sentence encoder names the objects from the instruction) or '' (the VLM's classifier), "
                         f"got {cfg.namer!r}")
    run_config, done = begin_run(cfg, cfg.run_config(), (CACHE_DIR,), dataset=cfg.dataset)
    if done is not None:
        return done
    accelerator = accelerator or make_accelerator(cfg.mixed_precision)
    out = Path(cfg.out)
    resuming = cfg.resume and has_train_state(out)
    loaded = load_policy(out if resuming else cfg.init, device=accelerator.device)
    policy = loaded.policy
    pcfg = policy.config
    if cfg.namer and pcfg.pose is None:
        raise ValueError(f"--namer needs the pose head; {cfg.init} was built without a pose head (PolicyConfig.pose)")
    if cfg.train_queries and policy.uses_prefix:
        raise ValueError(f"--train-queries: {cfg.init} is a {pcfg.policy_type} policy, whose expert has no queries "
                         f"(--train-vlm trains its VLM)")
    if cfg.camera not in (None, pcfg.camera):
        raise ValueError(f"--camera {cfg.camera!r}: {cfg.init} was trained on camera {pcfg.camera!r} in stage 1")
    if dataset is None:
        if not cfg.dataset:
            raise ValueError("--dataset is required")
        normalizer = normalizer or dataset_normalizer(cfg.dataset, pcfg)
        dataset = Stage2Dataset.from_dataset(cfg.dataset, pcfg.policy_type, pcfg.chunk_size, normalizer,
                                             pcfg.camera, pcfg.use_state, pcfg.action_space, cfg.frame_stride)
    elif normalizer is None:
        normalizer = dataset.normalizer
    if (dataset.horizon, dataset.policy_type, dataset.action_space) != (pcfg.chunk_size, pcfg.policy_type,
                                                                        pcfg.action_space):
        raise ValueError(f"dataset (horizon {dataset.horizon}, {dataset.policy_type}, {dataset.action_space} actions) "
                         f"does not match the policy (chunk_size {pcfg.chunk_size}, {pcfg.policy_type}, "
                         f"{pcfg.action_space} actions)")
    texts = {dataset.frames.instruction(e) for e, _ in dataset.keys} | set((dataset.reasoning or {}).values())
    for text in texts:  # a special token in the data fails now, not mid-run
        check_free_text(policy.processor.tokenizer, text)
    namer_report = {"namer": loaded.extra["namer"]} if resuming and "namer" in loaded.extra else {}
    # --namer text, fitted before the first step (a resumed run has it in its weights): the
    # namer here, its presence head once the pose maps are cached
    catalog = [dataset_catalog(dataset)] if cfg.namer == "text" and not resuming else None
    if catalog:
        namer_report = fit_namer(policy, dataset, catalog, cfg.text_encoder)
    if cfg.namer == "reasoning":  # nothing to fit: the pose head reads the reasoning's pair
        pcfg.pose.namer = "reasoning"
        pcfg.validate()
    named = select_trainable(policy, cfg.train_vlm, cfg.train_queries)

    actions = torch.from_numpy(np.stack([dataset.chunk(i) for i in range(len(dataset))]))  # (S, H, A)
    states = (torch.from_numpy(np.stack([dataset.state(i) for i in range(len(dataset))]))
              if pcfg.use_state else None)  # (S, 7)
    features = prompt_states = None
    fingerprint = {"init": checkpoint_fingerprint(cfg.init), "samples": samples_fingerprint(dataset),
                   "dataset": dataset_fingerprint(cfg.dataset) if cfg.dataset else None}
    if cfg.cached:
        features, prompt_states = build_or_load(out / CACHE_DIR, {**fingerprint, "prompt_state": "mean"}, policy,
                                                dataset, cfg.cache_batch_size, accelerator, progress=cfg.progress)

    poses: dict[str, torch.Tensor] = {}
    if pcfg.pose is not None:
        poses, calibration = object_pose_labels(dataset, policy.object_poses, cfg.pose_labels)
        poses["pose_maps"] = build_or_load_pose_maps(out / CACHE_DIR, fingerprint, policy.object_poses, dataset,
                                                     progress=cfg.progress)
        if not resuming:  # a resumed run has them in its weights
            policy.object_poses.set_statistics(poses["raw_state"].numpy(), poses["env_state"].numpy(),
                                               poses["pose_condition"].numpy())
            policy.object_poses.localizer.set_camera(calibration)
        if catalog:
            scenes = demo_scene_labels(dataset, policy.object_poses.objects, object_table(catalog))
            namer_report["namer"]["presence_accuracy"] = fit_presence(policy.object_poses, poses["pose_maps"],
                                                                      scenes, seed=cfg.seed)

    device = accelerator.device

    def make_batch(indices: np.ndarray) -> dict[str, Any]:
        idx = torch.from_numpy(indices)
        batch: dict[str, Any] = {"actions": actions[idx].to(device), **{k: v[idx].to(device) for k, v in poses.items()}}
        if states is not None:
            batch["state"] = states[idx].to(device)
        if features is not None:
            batch["features"] = features[idx].to(device)
            batch["prompt_states"] = prompt_states[idx].to(device)
        else:
            examples = [dataset[int(i)] for i in indices]
            batch["vlm"] = policy.build_action_batch(
                [x.image for x in examples], [x.instruction for x in examples],
                [x.reasoning for x in examples] if dataset.reasoning else None)
        return batch

    extra = {"stage": 2, "init": str(cfg.init), "train": {k: v for k, v in asdict(cfg).items()
                                                          if not isinstance(v, (set, tuple))},
             "command": command_line("intentionvla train stage2", cfg), **namer_report,
             **execution_extra(min(cfg.steps_per_chunk, pcfg.chunk_size)),
             **{k: loaded.extra[k] for k in INHERITED_EXTRA if k in loaded.extra}}

    def save_checkpoint(path: Path, write_extra) -> None:
        save_policy(policy, path, normalizer, extra, write_extra)

    policy.action_expert.train()
    return run_training(
        config=cfg, objective=DiffusionObjective(policy, cfg.n_noise_samples, not cfg.train_vlm), named_params=named,
        order=SampleOrder(len(dataset), cfg.seed), make_batch=make_batch,
        save_checkpoint=save_checkpoint, run_config={**run_config, "cache": fingerprint["samples"]},
        accelerator=accelerator, carry=(CACHE_DIR,),
    )
