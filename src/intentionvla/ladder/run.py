"""The diagnostic ladder: record (or reuse) demonstrations, train each rung, evaluate it
in closed loop, write one JSON. A failure lives on the first rung that fails.

    run_ladder(LadderConfig) -> {"rungs": {name: {"success_rate", "grasp_rate",
                                 "closest_approach_m", "trials", "train_s", ...}}, "config": {...}}

Every stage resumes: recording skips recorded slots, training continues from its train
state, evaluation from its trial log; a finished rung is only re-read.
"""
from __future__ import annotations

import functools
import math
import shutil
import time
import dataclasses
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from intentionvla.core.atomic import read_json, write_json
from intentionvla.core.policy_types import POLICY_TYPES, PolicyTypeName
from intentionvla.core.run_config import command_line, comma_separated
from intentionvla.model.configuration_intentionvla import PolicyConfig
from intentionvla.model.normalization import FeatureStats, Normalizer
from intentionvla.train.checkpointing import TRAIN_STATE_DIR, TRAINER_JSON
from intentionvla.train.recipe import RECIPES, Recipe, beside

from .conditions import ENV_STATE_KEY, check_env_state_names, check_rungs, privileged_condition, privileged_names
from .rung import (RungConfig, RungModel, RungPolicy, is_rung_checkpoint, load_rung, read_rung_config,
                   rung_env_kwargs, rung_extra, save_rung)
from .vision import FINAL_LAYER, refines

IMAGE_CACHE = "vision-features.safetensors"  # beside the rungs: frozen image tokens of the dataset


def image_cache_name(layer: int, refined: bool = False) -> str:
    """The cache file of one trunk block's tokens (the final block keeps the plain name)."""
    suffix = ("" if layer == FINAL_LAYER else f"-layer{layer}") + ("-refined" if refined else "")
    return IMAGE_CACHE.replace(".safetensors", f"{suffix}.safetensors")


CONDITION_MIN_SCALE = 0.05  # floor of a condition dimension's half range (m, rad, one-hot units)
CONDITION_CLIP = 3.0


@dataclass
class LadderConfig:
    """Where does a failure live? Train and evaluate each rung of the diagnostic ladder
    (privileged state -> frozen vision -> full policy) on the same data, action expert and
    evaluation harness, and write one JSON (docs/training.md)."""

    out: str  # folder for the dataset (when recorded), rungs and eval logs
    dataset: str | None = None  # LeRobot v3.0 dataset with observation.environment_state (None: record <out>/dataset with the scripted expert)
    episodes_per_task: int = 30  # demonstrations per in-distribution task when recording
    action_noise: float = 0.0  # when recording: std (m) of noise injected into executed actions (DART); helps delta, not relative
    appearances: str = "fixed"  # when recording: "varied" gives the hand one of its appearances per episode (sim record --appearances)
    rungs: comma_separated(str) = field(default_factory=lambda: ["privileged"])  # privileged (rung 0), vision (rung 1), full (rung 2)
    trials: int = 20  # rollouts per task and suite
    suites: comma_separated(str) = field(default_factory=lambda: ["id-direct", "id-intention"])  # evaluation suites
    seed: int = 0  # seed of recording, training and evaluation
    steps: int = 5600  # optimizer steps per rung (20-25 min here for rung 0: 0.21-0.27 s a step on 2 quiet cores)
    batch_size: int = 64
    lr: float = 5e-4
    warmup_steps: int = 200
    n_noise_samples: int = 1
    action_space: str = "relative"  # what a chunk step means: relative targets (measured best) or the paper's per-step delta (model.action_space)
    ddim_init_noise: float = 0.0  # scale of the noise DDIM starts from: 0 deterministic (measured best), 1 samples as the paper
    steps_per_chunk: int = 8  # actions executed per policy call (the demo's); rung 2's checkpoint records it for eval and serve
    max_steps: int | None = None  # cap on each rollout's control steps, evaluation and refine_localizer's alike (None: the task's limit)
    curve_steps: comma_separated(int) = field(default_factory=list)  # also evaluate the rung after these many steps (snapshots taken while training)
    curve_chunks: comma_separated(int) = field(default_factory=list)  # also evaluate at these steps per chunk
    curve_trials: int = 10  # rollouts per task and suite, for the curves
    # rung 0's evaluation only: std of noise on the true object positions (m) and yaws (rad), a
    # localizer's error; the training is the same, the trial log is another
    pose_noise: float = 0.0  # rung 0's evaluation: std (m) of noise on the true object positions
    yaw_noise: float = 0.0  # rung 0's evaluation: std (rad) of noise on the true object yaws
    workers: int = 2  # evaluation processes
    record_workers: int = 2  # recording processes
    progress: bool = True  # progress bars
    # rung 2 (full): the real pipeline trains a named recipe (train.recipe.RECIPES; --config
    # NAME picks it, --recipe.FIELD overrides one of its settings)
    config: str = "sim-best"
    recipe: Recipe = field(default_factory=lambda: dataclasses.replace(RECIPES["sim-best"]))
    policy_type: PolicyTypeName = "intentionvla"  # rung 2's policy type: intentionvla, or a baseline by the same recipe
    # rung 1 (vision): the block of the frozen trunk its localizer reads (poses estimated by a
    # head trained on the true poses, read as rung 0 reads them)
    vision_layer: int = 6  # rung 1: the frozen MobileNetV2 block read (6: stride 8, with the localizer head refined in block 3; 18: 1280 channels at stride 32)
    json: str | None = None  # write the ladder report here
    objects: str | None = None  # YAML objects file merged over sim/objects.yaml for recording and evaluation
    tasks: str | None = None  # YAML tasks file merged over sim/tasks.yaml for recording and evaluation

    def validate(self) -> None:
        from intentionvla.model.action_space import ACTION_SPACES
        from intentionvla.sim.objects import APPEARANCES

        check_rungs(self.rungs)
        for name in ("episodes_per_task", "trials", "steps", "batch_size", "n_noise_samples", "steps_per_chunk",
                     "curve_trials", "workers", "record_workers"):
            if getattr(self, name) < 1:
                raise ValueError(f"--{name.replace('_', '-')} must be >= 1, got {getattr(self, name)}")
        if any(v < 1 for v in (*self.curve_steps, *self.curve_chunks)):
            raise ValueError(f"curve values must be >= 1, got {self.curve_steps} / {self.curve_chunks}")
        for name, value, known in (("action-space", self.action_space, ACTION_SPACES),
                                   ("policy-type", self.policy_type, tuple(POLICY_TYPES)),
                                   ("appearances", self.appearances, APPEARANCES)):
            if value not in known:
                raise ValueError(f"--{name} must be one of {', '.join(known)}, got {value!r}")
        if self.max_steps is not None and self.max_steps < 1:
            raise ValueError(f"--max-steps must be >= 1 (or None: the task's limit), got {self.max_steps}")
        if "full" in self.rungs:
            self.recipe.validate()
            if self.recipe.refine_localizer and self.curve_steps:
                raise ValueError("a recipe that refines its localizer with --curve-steps: the curve's snapshots are "
                                 "stage 2's, before the refinement; run them with --recipe.no-refine-localizer")


# ------------------------------------------------------------------------------ data
@dataclass
class RungData:
    conditions: np.ndarray  # (S, F) raw
    chunks: np.ndarray  # (S, H, A) raw actions
    tasks: list[str]
    names: list[str]
    images: torch.Tensor | None = None  # (S, T, C) fp16 frozen image tokens (vision rung)
    image_size: int = 0
    # the localizer's inputs and labels: "state" (S, 7), "task" (S,) index, "env_state" (S, 10), "pixels" (S, 2, 2)
    localizer: dict[str, np.ndarray] | None = None
    calibration: dict | None = None  # the localizer's fixed camera (sim.calibration)


def load_rung_data(rung: str, root: str | Path, horizon: int, action_space: str = "delta",
                   image_cache: str | Path | None = None, progress: bool = True,
                   vision_layer: int = 6) -> RungData:
    """Every frame of a LeRobot v3.0 dataset -> (the rung's condition, action chunk in
    `action_space`, model.action_space) [+ frozen image tokens, cached at `image_cache`;
    + the localizer's labels when the vision rung localizes]."""
    from intentionvla.data.lerobot_v3 import LeRobotV3Dataset
    from intentionvla.model.action_space import chunk_targets

    from intentionvla.model.object_poses import fixed_calibration, image_positions

    from .vision import CAMERA

    ds = LeRobotV3Dataset(root)
    localizes = rung == "vision"  # rung 1 reads rung 0's condition, its poses estimated from the image
    if rung in ("privileged", "vision"):  # both train on the true poses
        feature = ds.features.get(ENV_STATE_KEY)
        if feature is None:
            raise ValueError(f"{root} has no {ENV_STATE_KEY} (true object poses): rung 0 and the localizing rung 1 "
                             f"need it; record the dataset with `intentionvla sim record` (sim version 2) or add "
                             f"that feature")
        check_env_state_names(feature.get("names"), str(root))
    metas = [ds.episode_meta(e) for e in range(ds.num_episodes)]
    episodes = [(meta["task_id"], ds.episode_frames(e)) for e, meta in enumerate(metas)]
    tasks = sorted({task for task, _ in episodes})
    calibration = fixed_calibration(metas, CAMERA, str(root)) if localizes else None
    conditions, chunks = [], []
    labels: dict[str, list[np.ndarray]] = {"state": [], "task": [], "env_state": [], "pixels": []}
    for task, frames in episodes:
        actions, state = frames["action"], frames["observation.state"]
        conditions.append(privileged_condition(state, frames[ENV_STATE_KEY], [task] * len(actions), tasks))
        chunks.append(chunk_targets(actions, state[:, :3], horizon, action_space))
        if localizes:
            labels["state"].append(state.astype(np.float32))
            labels["task"].append(np.full(len(actions), tasks.index(task)))
            labels["env_state"].append(frames[ENV_STATE_KEY].astype(np.float32))
            labels["pixels"].append(image_positions(frames[ENV_STATE_KEY], calibration))  # (T, 2, 2)
    data = RungData(np.concatenate(conditions), np.concatenate(chunks), tasks,
                    privileged_names(tasks))
    if rung == "vision":
        from .vision import cached_image_tokens

        if image_cache is None:
            raise ValueError("the vision rung needs a path for its image-feature cache")
        data.images = cached_image_tokens(root, image_cache, progress=progress, layer=vision_layer,
                                          refined=refines(vision_layer))
        data.image_size = int(ds.features[f"observation.images.{CAMERA}"]["shape"][0])
    if localizes:
        data.localizer = {k: np.concatenate(v) for k, v in labels.items()}
        data.calibration = calibration
    return data


def rung_normalizer(data: RungData, dataset_root: str | Path, expert: PolicyConfig) -> Normalizer:
    """Actions as the real policy normalizes them (train.normalization.dataset_normalizer);
    the condition over the training frames, with a scale floor and a clip."""
    from intentionvla.train.normalization import dataset_normalizer

    action = dataset_normalizer(dataset_root, expert, data.chunks).stats["action"]  # chunks built once
    return Normalizer({"action": action, "condition": FeatureStats.from_data(data.conditions)},
                      expert.normalization_mode, min_scale={"condition": CONDITION_MIN_SCALE},
                      clip={"condition": CONDITION_CLIP})


# -------------------------------------------------------------------------- training
def train_rung(cfg: LadderConfig, rung: str, dataset: str | Path, out: Path,
               expert: PolicyConfig | None = None) -> dict[str, Any]:
    """Train one rung into `out` (resumable); returns {"train_s", "final_loss", "steps"}."""
    from intentionvla.train.data import dataset_fingerprint
    from intentionvla.train.loop import LoopConfig, finished_run, read_log

    if rung == "full":
        from .full import train_full

        times = train_full(cfg, Path(dataset), out)
        logged = [r["loss"] for r in read_log(out)][-10:]
        return {**times, "steps": trained_steps(out),
                "final_loss": round(float(np.mean(logged)), 5) if logged else None}

    loop = LoopConfig(out=str(out), steps=cfg.steps, batch_size=cfg.batch_size, lr=cfg.lr,
                      warmup_steps=cfg.warmup_steps, seed=cfg.seed, resume=True,
                      save_every=math.gcd(*cfg.curve_steps) if cfg.curve_steps else 1000,
                      progress=cfg.progress, log_every=50)
    run_config = {"stage": f"ladder-{rung}", "batch_size": cfg.batch_size, "seed": cfg.seed,
                  **({"vision_layer": cfg.vision_layer} if rung == "vision" else {}),
                  "n_noise_samples": cfg.n_noise_samples, "action_space": cfg.action_space,
                  "ddim_init_noise": cfg.ddim_init_noise,
                  "dataset_fingerprint": dataset_fingerprint(dataset)}
    if finished_run(loop, run_config) is None:
        expert = expert or PolicyConfig(action_space=cfg.action_space, ddim_init_noise=cfg.ddim_init_noise)
        _train(cfg, rung, dataset, out, loop, run_config, expert)
    logged = [r["loss"] for r in read_log(out)][-10:]  # the last 500 steps
    train = rung_extra(out)["train"]
    return {**train, "steps": trained_steps(out), "final_loss": round(float(np.mean(logged)), 5) if logged else None}


def trained_steps(checkpoint: Path) -> int:
    """Optimizer steps behind a rung checkpoint (its train state)."""
    return int(read_json(checkpoint / TRAIN_STATE_DIR / TRAINER_JSON, "train state")["step"])


def snapshot_dir(checkpoint: Path, step: int) -> Path:
    return beside(checkpoint, "snapshots") / f"step-{step}"


def _train(cfg: LadderConfig, rung: str, dataset: str | Path, out: Path, loop, run_config: dict[str, Any],
           expert: PolicyConfig) -> None:
    from intentionvla.train.data import SampleOrder
    from intentionvla.train.loop import make_accelerator, run_training

    data = load_rung_data(rung, dataset, expert.chunk_size, expert.action_space,
                          image_cache=out.parent / image_cache_name(cfg.vision_layer, refines(cfg.vision_layer)),
                          progress=cfg.progress, vision_layer=cfg.vision_layer)
    normalizer = rung_normalizer(data, dataset, expert)
    images = data.images
    config = RungConfig(rung=rung, condition_names=data.names, tasks=data.tasks, expert=expert,
                        image_tokens=0 if images is None else int(images.shape[1]),
                        image_dim=0 if images is None else int(images.shape[2]), image_size=data.image_size,
                        vision_layer=cfg.vision_layer)
    resuming = is_rung_checkpoint(out)
    model = load_rung(out)[0] if resuming else RungModel(config)
    localizer = {k: torch.from_numpy(v) for k, v in (data.localizer or {}).items()}
    if model.localizer is not None and not resuming:
        model.localizer.set_statistics(data.localizer["state"], data.localizer["env_state"])
        model.localizer.set_camera(data.calibration)
    conditions = torch.from_numpy(np.asarray(normalizer.normalize("condition", data.conditions), np.float32))
    chunks = torch.from_numpy(np.asarray(normalizer.normalize("action", data.chunks), np.float32))

    def make_batch(indices: np.ndarray) -> dict[str, Any]:
        idx = torch.from_numpy(indices)
        batch = {"condition": conditions[idx], "actions": chunks[idx], "n_noise_samples": cfg.n_noise_samples}
        if images is not None:
            batch["image"] = images[idx].float()  # (B, T, C)
        batch.update({k: v[idx] for k, v in localizer.items()})  # the localizer's inputs and labels
        return batch

    previous_s = rung_extra(out)["train"]["train_s"] if resuming else 0.0
    started = time.perf_counter()
    step = trained_steps(out) if resuming else 0

    def make_batch_counted(indices: np.ndarray) -> dict[str, Any]:
        nonlocal step
        step += 1  # one batch per optimizer step (no accumulation here)
        return make_batch(indices)

    def save(path: Path, write_extra) -> None:
        train = {"train_s": round(previous_s + time.perf_counter() - started, 1), "samples": len(chunks)}
        save_rung(model, normalizer, path, {"dataset": str(dataset), "train": train}, write_extra)
        if step in cfg.curve_steps and step != cfg.steps:  # a snapshot for the training curve
            snapshot = snapshot_dir(path, step)
            save_rung(model, normalizer, snapshot, {"dataset": str(dataset), "train": train},
                      lambda tmp: shutil.copytree(path / TRAIN_STATE_DIR, tmp / TRAIN_STATE_DIR))

    model.train()
    run_training(config=loop, objective=model, named_params=list(model.named_parameters()),
                 order=SampleOrder(len(chunks), cfg.seed), make_batch=make_batch_counted, save_checkpoint=save,
                 run_config=run_config, accelerator=make_accelerator("no"))


# ------------------------------------------------------------------------ evaluation
def evaluate_rung(cfg: LadderConfig, rung: str, checkpoint: Path, steps_per_chunk: int | None = None,
                  trials: int | None = None) -> dict[str, Any]:
    """Closed-loop success of a trained rung on `cfg.suites` (resumable trial log)."""
    from intentionvla.eval.runner import evaluate

    spc = steps_per_chunk or cfg.steps_per_chunk
    trials = trials or cfg.trials
    noise = (cfg.pose_noise, cfg.yaw_noise) if rung == "privileged" else (0.0, 0.0)
    tag = (f"-noise{noise[0]:g}-{noise[1]:g}" if any(noise) else "") + (f"-max{cfg.max_steps}" if cfg.max_steps else "")
    log = beside(checkpoint, f"eval-step{trained_steps(checkpoint)}-spc{spc}-t{trials}{tag}.jsonl")
    if is_rung_checkpoint(checkpoint):
        spec = functools.partial(RungPolicy, str(checkpoint), *noise)
        env_kwargs = rung_env_kwargs(read_rung_config(checkpoint)[0])  # the config only, no weights
    else:  # rung 2: a policy checkpoint, evaluated exactly as `intentionvla eval` does
        spec, env_kwargs = str(checkpoint), None
    results = evaluate(spec, cfg.suites, trials, seed=cfg.seed,
                       workers=cfg.workers, steps_per_chunk=spc, max_steps=cfg.max_steps, label=f"ladder-{rung}",
                       env_kwargs=env_kwargs, resume_log=log, progress=cfg.progress)
    records = results["trials"]
    closest = [r["min_target_distance_m"] for r in records if r.get("min_target_distance_m") is not None]
    return {
        "success_rate": float(np.mean([r["success"] for r in records])),
        "grasp_rate": float(np.mean([r["grasped"] for r in records])),
        "closest_approach_m": float(np.median(closest)) if closest else None,
        "trials": len(records),
        "steps_per_chunk": spc,
        "suites": {name: {k: s[k] for k in ("success_rate", "grasp_rate", "placed_rate", "trials") if k in s}
                   for name, s in results["suites"].items()},
        "tasks": {f"{name}/{task}": t["success_rate"] for name, s in results["suites"].items()
                  for task, t in s["tasks"].items()},
    }


# ---------------------------------------------------------------------------- ladder
def ensure_dataset(cfg: LadderConfig) -> Path:
    """The dataset to train on: the user's, or <out>/dataset recorded (resumably) here."""
    if cfg.dataset:
        root = Path(cfg.dataset)
        if not (root / "meta" / "info.json").is_file():
            raise FileNotFoundError(f"not a LeRobot v3.0 dataset: {root}/meta/info.json is missing")
        return root
    from intentionvla.sim.record import record_dataset

    root = Path(cfg.out) / "dataset"
    record_dataset("train", cfg.episodes_per_task, root, seed=cfg.seed, workers=cfg.record_workers,
                   action_noise=cfg.action_noise, appearances=cfg.appearances)
    return root


def run_ladder(cfg: LadderConfig) -> dict[str, Any]:
    """Every rung of `cfg`; the report is written to `cfg.json` (if set) after each."""
    from intentionvla.eval.runner import environment_info
    from intentionvla.sim.catalog_files import use_catalog_files

    cfg.validate()
    rungs = check_rungs(cfg.rungs)
    catalog_files = use_catalog_files(cfg.objects, cfg.tasks)  # for the recording and every rung's eval
    dataset = ensure_dataset(cfg)

    source = read_json(dataset / "meta" / "info.json", "dataset info").get("source")
    report: dict[str, Any] = {"rungs": {}, "config": {**asdict(cfg), "dataset": str(dataset),
                                                      "command": ladder_command(cfg),
                                                      "dataset_source": source, "catalog_files": catalog_files,
                                                      **environment_info()}}
    for rung in rungs:
        checkpoint = Path(cfg.out) / rung
        train = train_rung(cfg, rung, dataset, checkpoint)
        spc = cfg.recipe.steps_per_chunk if rung == "full" else None  # rung 2: its recipe's, as its checkpoint says
        report["rungs"][rung] = {**evaluate_rung(cfg, rung, checkpoint, spc), "train_s": train["train_s"],
                                 "train_steps": train["steps"], "final_loss": train.get("final_loss")}
        curves = training_curves(cfg, rung, checkpoint)
        if curves:
            report["rungs"][rung]["curves"] = curves
        if cfg.json:
            write_json(cfg.json, report)  # after each rung: a crash keeps what is done
    if cfg.json:
        write_json(cfg.json, report)
    return report


def ladder_command(cfg: LadderConfig) -> str:
    """The command that re-runs `cfg`: its recipe by name, and the flags that differ."""
    return command_line("intentionvla ladder", cfg, cfg.config,
                        dataclasses.replace(cfg, recipe=RECIPES[cfg.config]) if cfg.config in RECIPES else None)


def training_curves(cfg: LadderConfig, rung: str, checkpoint: Path) -> dict[str, list[dict[str, Any]]]:
    """Success against training steps (snapshots) and against steps executed per chunk."""
    keep = ("success_rate", "grasp_rate", "closest_approach_m", "trials")
    curves: dict[str, list[dict[str, Any]]] = {}
    for step in sorted(cfg.curve_steps):
        last = cfg.recipe.stage2_steps if rung == "full" else cfg.steps
        path = checkpoint if step == last else snapshot_dir(checkpoint, step)
        if not is_rung_checkpoint(path):
            raise FileNotFoundError(f"no snapshot at {path}: --curve-steps must be set before training")
        r = evaluate_rung(cfg, rung, path, trials=cfg.curve_trials)
        curves.setdefault("train_steps", []).append({"train_steps": step, **{k: r[k] for k in keep}})
    for spc in sorted(cfg.curve_chunks):
        r = evaluate_rung(cfg, rung, checkpoint, steps_per_chunk=spc, trials=cfg.curve_trials)
        curves.setdefault("steps_per_chunk", []).append({"steps_per_chunk": spc, **{k: r[k] for k in keep}})
    return curves


def format_report(report: dict[str, Any]) -> str:
    lines = [f"{'rung':12} {'success':>8} {'grasp':>7} {'closest cm':>11} {'trials':>7} {'train s':>8}"]
    for name, r in report["rungs"].items():
        closest = "-" if r["closest_approach_m"] is None else f"{100 * r['closest_approach_m']:.1f}"
        lines.append(f"{name:12} {r['success_rate']:8.1%} {r['grasp_rate']:7.1%} {closest:>11} "
                     f"{r['trials']:7d} {r['train_s']:8.0f}")
    return "\n".join(lines)
