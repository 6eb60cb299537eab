"""The object_poses localizer on the policy's own rollouts (DAgger for the pose head).

Stage 2 trains the localizer on the demonstrations' frames, where the gripper is always on
its way to, over, or holding the target. In closed loop the policy's arm is elsewhere (a
grasp a centimetre off, an empty closing, a re-grasp), and the estimates drift there: on
the static hand, section 15's policy is 9 of 20 with its own estimates and 16 of 20 with
the true poses in their place (docs/results.md, section 28). The simulator knows the true
poses of every frame, so the policy's own rollouts are labelled for free:

    collect_pose_frames(policy_dir, suites, trials, seed, every, out)
        roll the policy out (eval's runner and seeds); every `every`-th control step keep
        the frozen pose maps (T, 128) fp16, the end-effector state (7,), the true poses
        (10,) and the two objects' indices (2,) -> one safetensors file (+ the camera)
    refine_localizer(LocalizerConfig)
        fine-tune only the localizer on the demonstrations' frames and those rollout frames
        (a share of each batch) -> a policy checkpoint, everything else unchanged

Collect on seeds and suites the evaluation does not use (the defaults: the in-distribution
suites at seed 1; eval uses seed 0).
"""
from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from safetensors import safe_open
from safetensors.torch import save_file
from torch import nn
from tqdm.auto import tqdm

from intentionvla.core.atomic import atomic_path
from intentionvla.core.run_config import command_line

from .data import SampleOrder, Stage2Dataset, dataset_fingerprint
from .feature_cache import CACHE_DIR, build_or_load_pose_maps, checkpoint_fingerprint
from .loop import LoopConfig, LoopResult, check_out, finished_run, make_accelerator, run_training

FRAME_KEYS = ("maps", "raw_state", "env_state", "objects")
MAPS_BATCH = 64  # frames per pass of the frozen CNN


class _KeepFrames:
    """An env wrapper keeping every `every`-th step's frame, state, true poses and objects."""

    def __init__(self, env, camera: str, every: int, object_index) -> None:
        self.env, self.camera, self.every, self.object_index = env, camera, every, object_index
        self.images: list[np.ndarray] = []
        self.rows: dict[str, list] = {k: [] for k in FRAME_KEYS[1:]}
        self._step, self._objects = 0, None

    def reset(self, *args, **kwargs):
        from intentionvla.core.grammar import humanize

        obs, info = self.env.reset(*args, **kwargs)
        self._step = 0
        self._objects = self.object_index([(humanize(info["target_object"]), humanize(info["placement_object"]))])[0]
        self._keep(obs, info)
        return obs, info

    def step(self, action):
        out = self.env.step(action)
        self._step += 1
        if self._step % self.every == 0:
            self._keep(out[0], out[4])
        return out

    def _keep(self, obs, info) -> None:
        self.images.append(obs["images"][self.camera])
        self.rows["raw_state"].append(np.asarray(obs["state"], dtype=np.float32))
        self.rows["env_state"].append(np.asarray(info["environment_state"], dtype=np.float32))
        self.rows["objects"].append(self._objects)

    def __getattr__(self, name):
        return getattr(self.env, name)


def collect_pose_frames(policy_dir: str | Path, suites: list[str], trials: int, seed: int, every: int,
                        out: str | Path, steps_per_chunk: int | None = 8, max_steps: int | None = None,
                        progress: bool = True) -> dict[str, Any]:
    """Roll an object_poses policy out on eval's plan (`trials` per task of `suites`, `seed`;
    at most `max_steps` control steps each, None: the task's limit) and write its labelled
    frames to `out` (safetensors, atomically) -> a summary."""
    from intentionvla.eval.runner import RolloutSettings, make_env, parse_suites, plan_trials, run_trial
    from intentionvla.infer.policy import CheckpointPolicy

    if every < 1:
        raise ValueError(f"--every must be >= 1 control step, got {every}")
    policy = CheckpointPolicy.from_checkpoint(policy_dir)
    head = policy.engine.policy.object_poses
    if head is None:
        raise ValueError(f"{policy_dir} was built without object_poses: it has no localizer to collect frames for")
    plan = plan_trials(parse_suites(suites), trials, seed)
    env = _KeepFrames(make_env({"cameras": (policy.camera,)}), policy.camera, every, head.object_index)
    successes = 0
    try:
        for spec in tqdm(plan, desc="rollouts", disable=not progress, dynamic_ncols=True):
            successes += bool(run_trial(policy, env, spec, RolloutSettings(steps_per_chunk=steps_per_chunk,
                                                                 max_steps=max_steps))["success"])
        calibration = env.calibration()[policy.camera]
    finally:
        env.close()
    maps = torch.cat([head.maps(np.stack(env.images[i:i + MAPS_BATCH])).to(torch.float16).cpu()
                      for i in range(0, len(env.images), MAPS_BATCH)])  # (n, T, 128)
    tensors = {"maps": maps, **{k: torch.from_numpy(np.stack([np.asarray(v) for v in rows]))
                                for k, rows in env.rows.items()}}
    summary = {"policy": str(policy_dir), "suites": list(suites), "trials": trials, "seed": seed, "every": every,
               "rollouts": len(plan), "successes": successes, "frames": int(maps.shape[0]),
               "objects": list(head.objects)}
    with atomic_path(out) as tmp:
        save_file({k: v.contiguous() for k, v in tensors.items()}, str(tmp),
                  metadata={"summary": json.dumps(summary), "calibration": json.dumps(_jsonable(calibration))})
    return summary


def load_pose_frames(path: str | Path, objects: tuple[str, ...], calibration: dict) -> dict[str, torch.Tensor]:
    """A collect_pose_frames file -> its tensors + "pixels" (n, 2, 2), checked against the
    head's objects and the training data's camera."""
    from intentionvla.model.object_poses import image_positions

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path} not found: write it with `intentionvla train collect-poses`")
    with safe_open(str(path), framework="pt") as f:
        meta = f.metadata() or {}
        missing = [k for k in FRAME_KEYS if k not in f.keys()]
        if missing or "summary" not in meta or "calibration" not in meta:
            raise ValueError(f"{path} is not a rollout-frames file (missing {missing or 'its metadata'})")
        tensors = {k: f.get_tensor(k) for k in FRAME_KEYS}
    summary = json.loads(meta["summary"])
    if tuple(summary["objects"]) != tuple(objects):
        raise ValueError(f"{path} indexes the objects {summary['objects']}; this localizer's are {list(objects)}")
    theirs = json.loads(meta["calibration"])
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

    def run_config(self) -> dict[str, Any]:
        keep = ("policy", "frames", "frames_share", "seed", "batch_size", "grad_accum")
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
    check_out(cfg, cfg.run_config(), (CACHE_DIR,), dataset=cfg.dataset)
    done = finished_run(cfg, cfg.run_config())
    if done is not None:
        return done
    accelerator = make_accelerator(cfg.mixed_precision)
    from .checkpointing import has_train_state

    resuming = cfg.resume and has_train_state(Path(cfg.out))
    loaded = load_policy(cfg.out if resuming else cfg.policy, device=accelerator.device)
    policy, pcfg = loaded.policy, loaded.policy.config
    head = policy.object_poses
    if head is None:
        raise ValueError(f"{cfg.policy} was built without object_poses: it has no localizer to refine")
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
             "localizer": {"train": _jsonable(asdict(cfg)), "demo_frames": n_demo, "rollout_frames": n_frames},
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


def _jsonable(d: dict) -> dict:
    return {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in d.items()
            if isinstance(v, (str, int, float, bool, list, dict, type(None), np.ndarray))}
