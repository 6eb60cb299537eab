"""Rung 2: the full IntentionVLA policy (or a baseline, `policy_type`) on a backbone
preset, made by the real pipeline (annotate -> stage 1 -> stage 2) from the ladder's
dataset and evaluated by the same harness, seeds and chunk execution as the rungs below it.

    <out>/full-stage1/   stage-1 checkpoint (the VLM trained on the reasoning data)
    <out>/full/          the policy (stage 2: queries + connector + DiT on the frozen VLM)
    <out>/full-train.json  wall seconds of each stage (kept across resumes)
  with refine_localizer (object_poses): stage 2 writes <out>/full-stage2/, its rollouts on the
  in-distribution suites at seed + 1 <out>/full-rollout-poses.safetensors, and <out>/full/ is
  that policy with its localizer refined on them (train.pose_frames)
  with ground_scenes as well: that refinement writes <out>/full-refined/, the expert's grounding
  scenes <out>/full-grounding.safetensors, and <out>/full/ is the refined policy with its pose
  head grown by the scenes' kinds and a text namer fitted (train localizer --add-objects --namer text)

Every step resumes: annotation skips annotated episodes, each stage continues from its
train state, and a finished stage is only re-read.
"""
from __future__ import annotations

import time
from pathlib import Path
from typing import Any

from intentionvla.core.atomic import read_json, write_json
from intentionvla.model.configuration_intentionvla import lm_layers_override

TIMES_FILE = "full-train.json"
SAVE_EVERY = 100  # steps between the stages' checkpoints (a crash loses at most this many)


def annotate(dataset: Path, progress: bool = True) -> None:
    """Annotate the dataset (template reasoner, simulator detector) unless it is done."""
    from intentionvla.annotate.grounding import make_detector
    from intentionvla.annotate.intention import make_reasoner
    from intentionvla.annotate.pipeline import AnnotationPipeline, open_dataset

    AnnotationPipeline(dataset, open_dataset(dataset), make_reasoner("template"), make_detector("sim", None),
                       workers=1, progress=progress).run()


def _timed(times: dict[str, float], key: str, run) -> None:
    start = time.perf_counter()
    result = run()
    if result.losses:  # trained now (not only re-read): add this run's time
        times[key] = round(times.get(key, 0.0) + time.perf_counter() - start, 1)


def beside(out: Path, name: str) -> Path:
    """<out>-<name>: where the ladder keeps what belongs to a checkpoint next to it (a
    step's output, its snapshots, its trial logs)."""
    return out.parent / f"{out.name}-{name}"


def train_full(cfg: Any, dataset: Path, out: Path) -> dict[str, Any]:
    """Train rung 2 into `out` (resumable) -> {"train_s", "stage1_s", "stage2_s", "steps"}."""
    from intentionvla.train.stage1 import Stage1Config, run_stage1
    from intentionvla.train.stage2 import Stage2Config, run_stage2

    annotate(dataset, cfg.progress)
    stage1 = beside(out, "stage1")
    times_file = out.parent / TIMES_FILE
    times = read_json(times_file, "rung-2 train times") if times_file.is_file() else {}
    overrides = {"action_space": cfg.action_space, "ddim_init_noise": cfg.ddim_init_noise, "use_state": cfg.use_state,
                 "object_poses": cfg.object_poses, "pose_selector": cfg.pose_selector,
                 "pose_readout": cfg.pose_readout,
                 **lm_layers_override(cfg.preset, cfg.lm_layers)}
    loop = dict(seed=cfg.seed, resume=True, progress=cfg.progress, log_every=50, save_every=SAVE_EVERY)
    _timed(times, "stage1_s", lambda: run_stage1(Stage1Config(
        out=str(stage1), dataset=str(dataset), preset=cfg.preset, policy_type=cfg.policy_type, steps=cfg.stage1_steps,
        batch_size=cfg.stage1_batch_size, lr=cfg.stage1_lr, lora=cfg.lora, mixed_precision=cfg.mixed_precision,
        model_overrides=overrides, **loop)))
    write_json(times_file, times)
    stage2 = beside(out, "stage2") if cfg.refine_localizer else out
    _timed(times, "stage2_s", lambda: run_stage2(Stage2Config(
        out=str(stage2), dataset=str(dataset), init=str(stage1), steps=cfg.steps, batch_size=cfg.batch_size,
        lr=cfg.lr, warmup_steps=cfg.warmup_steps, n_noise_samples=cfg.n_noise_samples,
        estimated_poses=cfg.estimated_poses, steps_per_chunk=cfg.steps_per_chunk,
        pose_labels="environment_state",  # the diagnostic rung (and its refinement on rollouts) reads the true poses
        **loop)))
    write_json(times_file, times)
    if cfg.refine_localizer:
        refine(cfg, dataset, stage2, out, times, loop)
        write_json(times_file, times)
    return {"train_s": round(sum(times.values()), 1), **times}


ROLLOUT_POSES = "rollout-poses.safetensors"
GROUNDING_FRAMES = "grounding.safetensors"
REFINE_SUITES = ("id-direct", "id-intention")  # the policy's own rollouts, on the training distribution


def refine(cfg: Any, dataset: Path, policy: Path, out: Path, times: dict[str, float], loop: dict) -> None:
    """Roll `policy` out on REFINE_SUITES at seed + 1 (eval uses seed; cfg.refine_trials per
    task and suite, 6: 72 rollouts, about 3,000 frames at every 2nd step), then refine its
    localizer on those frames and the demonstrations (splitting its readout if
    cfg.refine_readout) into `out`; with cfg.ground_scenes, into <out>-refined, then grow that
    head by the grounding scenes' kinds with a text namer into `out`. Each step is skipped once done."""
    from intentionvla.eval.pose_frames import (GROUNDING_EVERY, GROUNDING_SEED, collect_grounding_frames,
                                               collect_pose_frames)
    from intentionvla.train.pose_frames import LocalizerConfig, refine_localizer

    def collect(name: str, key: str, run) -> Path:
        path = beside(out, name)
        if not path.is_file():
            start = time.perf_counter()
            run(path)
            times[key] = round(time.perf_counter() - start, 1)
        return path

    def localizer(key: str, **fields) -> None:
        _timed(times, key, lambda: refine_localizer(LocalizerConfig(
            dataset=str(dataset), steps=cfg.refine_steps, warmup_steps=min(100, cfg.refine_steps // 10),
            **fields, **loop)))

    frames = collect(ROLLOUT_POSES, "collect_poses_s", lambda path: collect_pose_frames(
        policy, list(REFINE_SUITES), cfg.refine_trials, cfg.seed + 1, 2, path, steps_per_chunk=cfg.steps_per_chunk,
        max_steps=cfg.max_steps, progress=cfg.progress))
    refined = beside(out, "refined") if cfg.ground_scenes else out
    localizer("localizer_s", out=str(refined), policy=str(policy), frames=[str(frames)], readout=cfg.refine_readout)
    if cfg.ground_scenes:
        scenes = collect(GROUNDING_FRAMES, "collect_grounding_s", lambda path: collect_grounding_frames(
            policy, cfg.ground_scenes, GROUNDING_SEED, GROUNDING_EVERY, path, progress=cfg.progress))
        localizer("grounding_s", out=str(out), policy=str(refined), frames=[str(frames), str(scenes)],
                  add_objects=True, namer="text", text_encoder=cfg.text_encoder)
