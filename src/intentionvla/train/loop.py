"""The training loop shared by both stages.

A stage supplies an *objective* (an `nn.Module` whose `forward(batch)` returns the mean
loss of the batch), the trainable parameters, a `SampleOrder` and a `make_batch(indices)`.
The loop does the rest: accelerate (device, DDP/FSDP, bf16), AdamW with warmup + cosine
(`transformers.get_scheduler`), gradient accumulation, gradient clipping, tqdm, a JSONL
loss log (TensorBoard / wandb when asked and installed), atomic periodic checkpoints and
exact resume from `<out>/train_state/`.

Batches: the global batch (`batch_size`, identical for any number of processes) is cut
into `world_size` rank slices and each slice into `grad_accum` micro-batches. Each
micro-batch loss (a mean over its `objective.loss_weight(batch)` elements, e.g. target
tokens) is re-weighted by its share of the global element count, so the update is the
gradient of the mean over the whole global batch: the same for 1 or N processes and any
accumulation.
"""
from __future__ import annotations

import functools
import json
import math
from contextlib import nullcontext
import os
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn
from tqdm.auto import tqdm

from intentionvla.core.atomic import read_json
from intentionvla.core.locks import exclusive_writer
from intentionvla.model.checkpoint import CONFIG_FILE, MARKER_FILE, checkpoint_kind, files_under, read_marker

from .checkpointing import (
    TRAIN_STATE_DIR,
    TRAINER_JSON,
    TrainState,
    capture_rng,
    carry_over,
    has_train_state,
    load_train_state,
    recover_interrupted_swap,
    restore_rng,
    save_train_state,
)
from .data import SampleOrder, rank_slice

LOG_FILE = "train_log.jsonl"


@dataclass
class LoopConfig:
    """Optimisation settings common to both stages (CLI flags of the same names)."""

    out: str  # the checkpoint dir to write (and --resume from)
    steps: int = 1000  # optimizer steps
    batch_size: int = 8  # global, across processes and accumulation
    grad_accum: int = 1  # micro-batches per step
    lr: float = 1e-4  # peak learning rate
    weight_decay: float = 0.0
    warmup_steps: int = 0
    lr_schedule: str = "cosine"  # any transformers.get_scheduler name
    max_grad_norm: float | None = 1.0  # gradient clipping (0 or None: none)
    seed: int = 0
    mixed_precision: str = "no"  # "no" | "bf16" (autocast, accelerate)
    log_every: int = 10
    save_every: int = 0  # checkpoint every N steps (0: only at the end)
    resume: bool = False  # continue the run in --out exactly (`intentionvla train resume --out DIR` needs no other flag)
    overwrite: bool = False  # start over in an --out that holds a checkpoint of this stage (never replaces other folders, nor files training did not write)
    allow_dataset_change: bool = False  # --resume on a dataset whose content changed since the run started
    stop_after: int | None = None  # leave after this many steps (as if interrupted)
    tensorboard: bool = False  # also log to <out>/tensorboard
    wandb: bool = False  # also log to Weights & Biases (if installed)
    progress: bool = True  # progress bars

    def validate(self, world_size: int = 1) -> None:
        for name in ("steps", "batch_size", "grad_accum", "log_every"):
            if getattr(self, name) < 1:
                raise ValueError(f"--{name.replace('_', '-')} must be >= 1, got {getattr(self, name)}")
        if self.lr <= 0 or not math.isfinite(self.lr):
            raise ValueError(f"--lr must be a positive number, got {self.lr}")
        if self.warmup_steps < 0 or self.save_every < 0:
            raise ValueError("--warmup-steps and --save-every must be >= 0")
        if self.mixed_precision not in ("no", "bf16"):
            raise ValueError(f"--mixed-precision must be 'no' or 'bf16', got {self.mixed_precision!r}")
        if self.batch_size % (world_size * self.grad_accum):
            raise ValueError(
                f"--batch-size {self.batch_size} must be divisible by processes x --grad-accum "
                f"= {world_size} x {self.grad_accum}"
            )


@dataclass
class LoopResult:
    step: int
    losses: list[float] = field(default_factory=list)  # per optimizer step (this run)
    seconds: float = 0.0
    samples_per_s: float = 0.0


def make_accelerator(mixed_precision: str = "no", cpu: bool | None = None):
    """An `accelerate.Accelerator` for this process (torchrun / accelerate launch env
    is picked up automatically); CPU unless CUDA is present."""
    from accelerate import Accelerator

    if cpu is None:
        cpu = not torch.cuda.is_available()
    return Accelerator(mixed_precision=mixed_precision, cpu=cpu)


def seed_everything(seed: int) -> None:
    import random

    random.seed(seed)
    np.random.seed(seed % 2**32)
    torch.manual_seed(seed)


def param_groups(named_params: list[tuple[str, nn.Parameter]], lr: float, weight_decay: float,
                 lr_scales: dict[str, float]) -> tuple[list[dict[str, Any]], list[str]]:
    """AdamW groups (matrices decay, vectors do not; each lr scale its own group) and the
    parameter names in the groups' order (the train state's key)."""
    for prefix, scale in lr_scales.items():
        if not (scale > 0 and math.isfinite(scale)):
            raise ValueError(f"the lr scale of {prefix!r} must be a positive number, got {scale}")

    def scale_of(name: str) -> float:
        return next((s for prefix, s in lr_scales.items() if name.startswith(prefix)), 1.0)

    members: dict[tuple[float, bool], list[tuple[str, nn.Parameter]]] = {}
    for name, p in named_params:
        members.setdefault((scale_of(name), p.ndim < 2), []).append((name, p))
    # lr-scale-1 groups first, matrices before vectors: a run without scales keeps its old order
    keys = sorted(members, key=lambda k: (k[0] != 1.0, k[0], k[1]))
    groups = [{"params": [p for _, p in members[k]], "lr": lr * k[0], "weight_decay": 0.0 if k[1] else weight_decay}
              for k in keys]
    return groups, [name for k in keys for name, _ in members[k]]


def run_training(
    *,
    config: LoopConfig,
    objective: nn.Module,
    named_params: list[tuple[str, nn.Parameter]],
    order: SampleOrder,
    make_batch: Callable[[np.ndarray], Any],
    save_checkpoint: Callable[[Path, Callable[[Path], None]], None],
    run_config: dict[str, Any],
    accelerator,
    carry: tuple[str, ...] = (),
    flops_per_sample: float | None = None,
    lr_scales: dict[str, float] | None = None,
) -> LoopResult:
    """Train `named_params` of `objective` for `config.steps` optimizer steps.

    `save_checkpoint(out, write_extra)` writes the policy checkpoint atomically (through
    `model.save_policy`), calling `write_extra(tmp_dir)` before the swap; the loop adds
    `train_state/` there and carries `carry` (e.g. a feature cache) over from the old
    checkpoint. With `config.resume` and a train state in `config.out`, the model must
    already hold the checkpoint's weights; optimizer, scheduler, RNG and data position
    are restored here.

    `lr_scales` maps a parameter-name prefix to a multiple of `config.lr` (the first
    prefix that matches; the others train at `config.lr`).

    RNG: rank 0's streams are saved and restored; other ranks are reseeded from
    (seed, rank, step) at the start and at every checkpoint, so a resumed run repeats an
    uninterrupted one for any number of processes.
    """
    from transformers import get_scheduler

    world, rank = accelerator.num_processes, accelerator.process_index
    config.validate(world)
    if not named_params:
        raise ValueError("nothing to train: no parameter requires grad")
    params = [p for _, p in named_params]
    groups, param_order = param_groups(named_params, config.lr, config.weight_decay, lr_scales or {})
    optimizer = torch.optim.AdamW(groups, lr=config.lr)
    scheduler = get_scheduler(config.lr_schedule, optimizer, num_warmup_steps=config.warmup_steps,
                              num_training_steps=config.steps)

    out = Path(config.out)
    step, position = 0, 0
    check_out(config, run_config, carry)
    if config.resume:
        recover_interrupted_swap(out)
        if has_train_state(out):
            state = load_train_state(out, param_order)
            _check_same_run(state.run_config, run_config, config.allow_dataset_change)
            optimizer.load_state_dict(state.optimizer)
            scheduler.load_state_dict(state.scheduler)
            restore_rng(state.rng)
            step, position = state.step, state.data_position
    if step == 0:
        seed_everything(config.seed)
    _reseed_other_ranks(config.seed, rank, step)
    carry = (LOG_FILE, "tensorboard", *carry)

    raw_objective = objective
    objective, optimizer = accelerator.prepare(objective, optimizer)
    log = _Logger(out, config, accelerator, resumed_at=step)
    micro = config.batch_size // (world * config.grad_accum)
    result = LoopResult(step=step)
    bar = tqdm(total=config.steps, initial=step, desc=f"train {run_config.get('stage', '')}".strip(),
               disable=not (config.progress and accelerator.is_main_process), dynamic_ncols=True)
    objective.train()
    t_start, samples_done = time.perf_counter(), 0
    while step < config.steps:
        t0 = time.perf_counter()
        mine = rank_slice(order.global_batch(position, config.batch_size), rank, world)
        step_loss = torch.zeros((), device=accelerator.device)
        batches = [make_batch(mine[k * micro : (k + 1) * micro]) for k in range(config.grad_accum)]
        weights = torch.tensor([float(raw_objective.loss_weight(b)) for b in batches], device=accelerator.device)
        total = accelerator.reduce(weights.sum(), reduction="sum")
        for k, batch in enumerate(batches):
            sync = k == config.grad_accum - 1
            with (accelerator.no_sync(objective) if not sync and world > 1 else nullcontext()):
                with accelerator.autocast():
                    loss = objective(batch) * (weights[k] * world / total)
                if not torch.isfinite(loss):
                    raise FloatingPointError(f"loss is {loss.item()} at step {step}: lower --lr?")
                accelerator.backward(loss)
            step_loss += loss.detach()
        if config.max_grad_norm:
            accelerator.clip_grad_norm_(params, config.max_grad_norm)
        optimizer.step()
        scheduler.step()
        optimizer.zero_grad(set_to_none=True)
        step, position = step + 1, position + config.batch_size
        global_loss = accelerator.reduce(step_loss, reduction="mean").item()  # global-batch mean
        result.losses.append(global_loss)
        samples_done += config.batch_size
        dt = time.perf_counter() - t0
        bar.update(1)
        bar.set_postfix(loss=f"{global_loss:.4f}")
        if step % config.log_every == 0 or step == config.steps:
            record = {"step": step, "loss": global_loss, "lr": scheduler.get_last_lr()[0],
                      "samples_per_s": config.batch_size / dt, "step_s": dt, "processes": world}
            if flops_per_sample:
                record["tflops"] = flops_per_sample * config.batch_size / dt / 1e12
            log.write(record)
        if (config.save_every and step % config.save_every == 0) or step == config.steps:
            state = TrainState(step=step, data_position=position, run_config=run_config,
                               optimizer=optimizer.state_dict(), scheduler=scheduler.state_dict(),
                               rng=capture_rng())
            _save(out, save_checkpoint, state, param_order, accelerator, carry)
            _reseed_other_ranks(config.seed, rank, step)
        if config.stop_after is not None and step >= config.stop_after:
            break
    bar.close()
    log.close()
    result.step = step
    result.seconds = time.perf_counter() - t_start
    result.samples_per_s = samples_done / result.seconds if result.seconds else 0.0
    return result


def check_out(config: LoopConfig, run_config: dict[str, Any], own: tuple[str, ...] = (),
              dataset: str | os.PathLike | None = None) -> None:
    """Refuse an --out that this run would damage, before any work: inside (or holding)
    --dataset; not a folder; a folder that is no checkpoint and holds more than the run's
    own files (its log, tensorboard/, `own` such as a feature cache); a checkpoint of
    another stage, or any checkpoint without --resume. --overwrite replaces only a folder
    that this project's marker (model.checkpoint.MARKER_FILE) names a checkpoint of this
    run's kind and that holds nothing the marker does not list. The checkpoint swap
    (`model.checkpoint.swap_into_place`) re-checks the last cases on its own."""
    out = Path(config.out)
    if dataset:
        data, where = Path(dataset).resolve(), out.resolve()
        if where == data or data in where.parents or where in data.parents:
            raise ValueError(f"--out {out} and --dataset {dataset} overlap: writing the checkpoint "
                             f"would replace the dataset; choose an --out outside it")
    if not out.exists():
        return
    if not out.is_dir():
        raise ValueError(f"--out {out} exists and is not a folder")
    if config.overwrite and (has_train_state(out) or (out / CONFIG_FILE).is_file()):
        _check_overwrite(out, checkpoint_kind(run_config.get("stage")), (LOG_FILE, "tensorboard", *own))
        return
    if has_train_state(out):
        saved = read_json(out / TRAIN_STATE_DIR / TRAINER_JSON, "train state").get("run_config", {})
        if saved.get("stage") != run_config.get("stage"):
            raise ValueError(f"--out {out} holds a stage-{saved.get('stage')} checkpoint, this is stage "
                             f"{run_config.get('stage')}: choose another --out")
        if not config.resume:
            raise ValueError(f"{out} already holds a training checkpoint: pass --resume to continue "
                             f"it, --overwrite to start over, or choose another --out")
        return
    if (out / CONFIG_FILE).is_file():
        raise ValueError(f"--out {out} holds a policy checkpoint that training did not write: "
                         f"choose another --out")
    foreign = sorted(p.name for p in out.iterdir() if p.name not in (LOG_FILE, "tensorboard", *own))
    if foreign:
        raise ValueError(f"--out {out} is not a checkpoint and holds {foreign[:5]}"
                         f"{' ...' if len(foreign) > 5 else ''}: training would replace the folder; "
                         f"choose another --out (an empty or new folder)")


def _check_overwrite(out: Path, kind: str, own: tuple[str, ...]) -> None:
    """--overwrite: `out` must be marked as a `kind` checkpoint and hold only what its
    marker lists and the run's `own` top-level names."""
    marker = read_marker(out)
    if marker is None:
        raise ValueError(f"--overwrite replaces only a checkpoint this project marked as its own "
                         f"({MARKER_FILE}); {out} has no marker (not written by intentionvla, or by a version "
                         f"before markers): delete it yourself if it is yours, or choose another --out")
    if marker["kind"] != kind:
        raise ValueError(f"--overwrite: {out} holds a {marker['kind']} checkpoint, this run writes a {kind} one; "
                         f"choose another --out")
    listed = set(marker["files"])
    foreign = [f for f in files_under(out) if f not in listed and f.split("/", 1)[0] not in own]
    if foreign:
        raise ValueError(f"--overwrite would delete files that training did not write: {foreign[:5]}"
                         f"{' ...' if len(foreign) > 5 else ''} in {out}; move them out, or choose another --out")


def finished_run(config: LoopConfig, run_config: dict[str, Any]) -> LoopResult | None:
    """With --resume on a checkpoint already trained to `config.steps` (or more): a result
    for it, read from its train-state JSON alone, so the caller skips loading data and
    models; None otherwise. The settings must match as in a real resume."""
    out = Path(config.out)
    if not (config.resume and has_train_state(out)):
        return None
    saved = read_json(out / TRAIN_STATE_DIR / TRAINER_JSON, "train state")
    if int(saved.get("step", 0)) < config.steps:
        return None
    _check_same_run(saved.get("run_config", {}), run_config, config.allow_dataset_change)
    print(f"{out} is already trained to step {saved['step']} (--steps {config.steps}): nothing to do")
    return LoopResult(step=int(saved["step"]))


def _save(out: Path, save_checkpoint: Callable[[Path, Callable[[Path], None]], None],
          state: TrainState, param_order: list[str], accelerator, carry: tuple[str, ...]) -> None:
    accelerator.wait_for_everyone()
    if accelerator.is_main_process:
        def write_extra(tmp: Path) -> None:
            save_train_state(tmp / TRAIN_STATE_DIR, state, param_order)
            carry_over(out, tmp, list(carry))

        save_checkpoint(out, write_extra)
    accelerator.wait_for_everyone()


def _reseed_other_ranks(seed: int, rank: int, step: int) -> None:
    if rank > 0:
        seed_everything(int(np.random.default_rng([seed, rank, step]).integers(2**62)))


# Settings that must not change when resuming (others, like --steps, may).
_RESUME_KEYS = ("stage", "batch_size", "grad_accum", "seed", "policy_type", "preset", "lora",
                "train_vlm", "train_queries", "drop", "format_weights", "action_space",
                "ddim_init_noise", "vision_layer", "frame_stride")


def _check_same_run(saved: dict, now: dict, allow_dataset_change: bool = False) -> None:
    changed = [k for k in _RESUME_KEYS if k in saved and k in now and saved[k] != now[k]]
    if changed:
        detail = ", ".join(f"{k}: {saved[k]!r} -> {now[k]!r}" for k in changed)
        raise ValueError(f"--resume with different settings than the checkpoint ({detail}); "
                         f"use the original settings or a new --out")
    key = "dataset_fingerprint"  # a run of an older version saved none: nothing to compare
    if key in saved and key in now and saved[key] != now[key] and not allow_dataset_change:
        raise ValueError(f"cannot resume: the dataset changed since the run started ({saved.get('dataset', '?')} "
                         f"was {str(saved[key])[:12]}, {now.get('dataset', '?')} is {str(now[key])[:12]}); the "
                         f"steps so far trained on other data. Resume on the original dataset, start over with "
                         f"--overwrite, or pass --allow-dataset-change to go on with this one")


def begin_run(config: LoopConfig, run_config: dict[str, Any], own: tuple[str, ...] = (),
              dataset: str | os.PathLike | None = None) -> tuple[dict[str, Any], LoopResult | None]:
    """The checks every trainer makes before any work: --out (check_out), then the run
    config with the dataset's fingerprint (with_dataset) -> (that config, the finished
    result if this exact run is already done, else None)."""
    check_out(config, run_config, own, dataset=dataset)
    run_config = with_dataset(run_config, dataset)
    return run_config, finished_run(config, run_config)


def with_dataset(run_config: dict[str, Any], dataset: str | os.PathLike | None) -> dict[str, Any]:
    """`run_config` plus the dataset it trains on: its path and content fingerprint
    (data.lerobot_v3.content_fingerprint), which a resume compares."""
    if not dataset or not (Path(dataset) / "meta").is_dir():
        return run_config
    from intentionvla.data.lerobot_v3 import content_fingerprint

    return {**run_config, "dataset": str(Path(dataset).resolve()), "dataset_fingerprint": content_fingerprint(dataset)}


def one_writer(run: Callable[..., LoopResult]) -> Callable[..., LoopResult]:
    """Decorate a stage's `run(cfg, ...)`: it holds `cfg.out`'s writer lock (core.locks)
    for the whole run, so a second run on the same --out fails at once with a clear error.
    Under DDP only rank 0 (environment RANK) takes it."""
    @functools.wraps(run)
    def locked(cfg, *args, **kwargs):
        if int(os.environ.get("RANK", "0") or 0) != 0:
            return run(cfg, *args, **kwargs)
        with exclusive_writer(cfg.out):
            return run(cfg, *args, **kwargs)
    return locked


class _Logger:
    """JSONL loss log (truncated to the resumed step), plus optional TensorBoard / wandb."""

    def __init__(self, out: Path, config: LoopConfig, accelerator, resumed_at: int):
        self.enabled = accelerator.is_main_process
        self.path = out / LOG_FILE
        self.tb = self.wandb = None
        if not self.enabled:
            return
        out.mkdir(parents=True, exist_ok=True)
        kept = []
        if resumed_at and self.path.is_file():
            kept = [l for l in self.path.read_text().splitlines()
                    if l.strip() and json.loads(l).get("step", 0) <= resumed_at]
        self.path.write_text("".join(l + "\n" for l in kept))
        self.file = self.path.open("a")
        if config.tensorboard:
            try:
                from torch.utils.tensorboard import SummaryWriter
            except ImportError as exc:
                raise ValueError("--tensorboard needs the `tensorboard` package "
                                 "(pip install tensorboard)") from exc
            self.tb = SummaryWriter(str(out / "tensorboard"))
        if config.wandb:
            try:
                import wandb
            except ImportError as exc:
                raise ValueError("--wandb needs the `wandb` package (pip install wandb)") from exc
            self.wandb = wandb.init(project="intentionvla", config=asdict(config), resume="allow")

    def write(self, record: dict) -> None:
        if not self.enabled:
            return
        record = {**record, "time": time.time()}
        self.file.write(json.dumps(record) + "\n")
        self.file.flush()
        if self.tb is not None:
            for k, v in record.items():
                if k not in ("step", "time"):
                    self.tb.add_scalar(f"train/{k}", v, record["step"])
        if self.wandb is not None:
            self.wandb.log(record, step=record["step"])

    def close(self) -> None:
        if self.enabled:
            self.file.close()
            if self.tb is not None:
                self.tb.close()
            if self.wandb is not None:
                self.wandb.finish()


def read_log(out: str | os.PathLike) -> list[dict]:
    """Records of `<out>/train_log.jsonl`."""
    path = Path(out) / LOG_FILE
    return [json.loads(l) for l in path.read_text().splitlines() if l.strip()] if path.is_file() else []
