"""`intentionvla train stage1|stage2`: the two training stages (see docs/training.md).

The same command runs on one process or under `torchrun` / `accelerate launch` (DDP).
"""
from __future__ import annotations

import argparse
import json
from typing import Any

from intentionvla.core.policy_types import POLICY_TYPES
from intentionvla.core.schema import CAMERA


def _add_loop_args(p: argparse.ArgumentParser, lr: float) -> None:
    p.add_argument("--dataset", required=True, help="LeRobot v3.0 dataset dir (annotated)")
    p.add_argument("--out", required=True, help="checkpoint dir to write (and --resume from)")
    p.add_argument("--steps", type=int, default=1000, help="optimizer steps (default 1000)")
    p.add_argument("--batch-size", type=int, default=8, help="global batch size (all processes)")
    p.add_argument("--grad-accum", type=int, default=1, help="micro-batches per step")
    p.add_argument("--lr", type=float, default=lr, help=f"peak learning rate (default {lr})")
    p.add_argument("--weight-decay", type=float, default=0.0)
    p.add_argument("--warmup-steps", type=int, default=0)
    p.add_argument("--lr-schedule", default="cosine", help="transformers.get_scheduler name")
    p.add_argument("--max-grad-norm", type=float, default=1.0, help="0 disables clipping")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--bf16", action="store_true", help="bf16 autocast (accelerate mixed precision)")
    p.add_argument("--log-every", type=int, default=10)
    p.add_argument("--save-every", type=int, default=0, help="checkpoint every N steps (0: at the end)")
    p.add_argument("--resume", action="store_true", help="continue the run in --out exactly")
    p.add_argument("--overwrite", action="store_true",
                   help="start over in an --out that holds a checkpoint (never replaces other folders)")
    p.add_argument("--camera", default=None,
                   help=f"dataset camera (stage 1 default: {CAMERA}; stage 2: the stage-1 checkpoint's)")
    p.add_argument("--tensorboard", action="store_true", help="also log to <out>/tensorboard")
    p.add_argument("--wandb", action="store_true", help="also log to Weights & Biases (if installed)")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")


def _loop_kwargs(args: argparse.Namespace) -> dict[str, Any]:
    return dict(
        out=args.out, steps=args.steps, batch_size=args.batch_size, grad_accum=args.grad_accum, lr=args.lr,
        weight_decay=args.weight_decay, warmup_steps=args.warmup_steps, lr_schedule=args.lr_schedule,
        max_grad_norm=args.max_grad_norm or None, seed=args.seed,
        mixed_precision="bf16" if args.bf16 else "no", log_every=args.log_every, save_every=args.save_every,
        resume=args.resume, overwrite=args.overwrite, tensorboard=args.tensorboard, wandb=args.wandb,
        progress=not args.no_progress,
        dataset=args.dataset, **({"camera": args.camera} if args.camera else {}),
    )


def _csv(value: str) -> list[str]:
    return [v.strip() for v in value.split(",") if v.strip()]


def _json_dict(value: str) -> dict:
    try:
        obj = json.loads(value)
    except json.JSONDecodeError as exc:
        raise argparse.ArgumentTypeError(f"not valid JSON: {exc}") from exc
    if not isinstance(obj, dict):
        raise argparse.ArgumentTypeError("must be a JSON object")
    return obj


def _stage1(args: argparse.Namespace) -> int:
    from .data import parse_format_weights
    from .stage1 import Stage1Config, run_stage1

    cfg = Stage1Config(
        **_loop_kwargs(args), preset=args.preset, model_path=args.model_path, policy_type=args.policy_type,
        drop=args.drop, format_weights=parse_format_weights(args.format_weights), lora=args.lora,
        lora_rank=args.lora_rank, vocab_size=args.vocab_size, dtype=args.dtype,
        model_overrides=args.model_config or {},
    )
    result = run_stage1(cfg)
    print(f"stage 1: {result.step} steps, final loss {result.losses[-1] if result.losses else float('nan'):.4f}, "
          f"{result.samples_per_s:.1f} samples/s -> {cfg.out}")
    return 0


def _probe_image(args: argparse.Namespace) -> int:
    from intentionvla.core.atomic import write_json
    from intentionvla.model.checkpoint import load_policy

    from .data import Stage1Dataset
    from .probe import IMAGE_VARIANTS, image_reliance

    policy = load_policy(args.policy).policy
    dataset = Stage1Dataset.from_dataset(args.dataset, policy.config.policy_type,
                                         camera=args.camera or policy.config.camera)
    result = image_reliance(policy, dataset, args.samples, args.seed, progress=not args.no_progress)
    print("cross-entropy per token | " + " | ".join(IMAGE_VARIANTS) + " | samples")
    for kind, row in result.items():
        print(f"{kind:23s} | " + " | ".join(f"{row[v]:.3f}" for v in IMAGE_VARIANTS) + f" | {row['samples']}")
    if args.json:
        write_json(args.json, {"policy": args.policy, "dataset": args.dataset, "seed": args.seed, "formats": result})
    return 0


def _stage2(args: argparse.Namespace) -> int:
    from .stage2 import Stage2Config, run_stage2

    cfg = Stage2Config(**_loop_kwargs(args), init=args.init, train_vlm=args.train_vlm,
                       train_queries=args.train_queries, n_noise_samples=args.n_noise_samples,
                       cache_batch_size=args.cache_batch_size, estimated_poses=args.estimated_poses)
    result = run_stage2(cfg)
    print(f"stage 2: {result.step} steps, final loss {result.losses[-1] if result.losses else float('nan'):.4f}, "
          f"{result.samples_per_s:.1f} samples/s -> {cfg.out}")
    return 0


def register(subparsers) -> None:
    train = subparsers.add_parser("train", help="train a policy (stage 1 reasoning, stage 2 actions)")
    stages = train.add_subparsers(dest="stage", metavar="STAGE")
    train.set_defaults(func=lambda args: (train.print_help(), 2)[1])

    s1 = stages.add_parser("stage1", help="embodied intention reasoning: cross-entropy on the VLM")
    _add_loop_args(s1, lr=1e-4)
    s1.add_argument("--preset", choices=("tiny", "small", "qwen2.5-vl"), default="tiny",
                    help="tiny: random Qwen2.5-VL (tests); small: pretrained MobileNetV2 + SmolLM2-135M from their "
                         "wheels; qwen2.5-vl: a local checkpoint (--model-path)")
    s1.add_argument("--model-path", help="local Hugging Face Qwen2.5-VL dir (preset qwen2.5-vl)")
    s1.add_argument("--policy-type", choices=list(POLICY_TYPES), default="intentionvla")
    s1.add_argument("--drop", type=_csv, default=[], help="drop formats: intention,spatial,compact (ablation)")
    s1.add_argument("--format-weights", default="", help="mixing weights, e.g. intention=1,spatial=1,compact=2")
    s1.add_argument("--lora", action="store_true", help="train LoRA adapters instead of the full VLM")
    s1.add_argument("--lora-rank", type=int, default=16)
    s1.add_argument("--vocab-size", type=int, default=4096, help="tiny preset tokenizer size")
    s1.add_argument("--dtype", choices=("float32", "bfloat16"), default="float32", help="backbone weights")
    s1.add_argument("--model-config", type=_json_dict, help="JSON PolicyConfig overrides (e.g. sizes)")
    s1.set_defaults(func=_stage1)

    s2 = stages.add_parser("stage2", help="action learning: diffusion on the query features")
    _add_loop_args(s2, lr=1e-4)
    s2.add_argument("--init", required=True, help="stage-1 checkpoint")
    s2.add_argument("--train-vlm", action="store_true", help="ablation: train VLM and action expert jointly")
    s2.add_argument("--train-queries", action="store_true",
                    help="train the queries through the frozen VLM (no feature cache)")
    s2.add_argument("--n-noise-samples", type=int, default=1, help="noise draws per sample per step")
    s2.add_argument("--cache-batch-size", type=int, default=16, help="batch size of the feature caching pass")
    s2.add_argument("--estimated-poses", type=float, default=0.0,
                    help="object_poses: share of samples whose DiT reads the localizer's estimate, not the true poses")
    s2.set_defaults(func=_stage2)

    probe = stages.add_parser(
        "probe-image", help="how much a trained VLM relies on the image (CE with true / shuffled / blank frames)")
    probe.add_argument("--policy", required=True, help="a stage-1 or stage-2 checkpoint")
    probe.add_argument("--dataset", required=True, help="annotated LeRobot v3.0 dataset")
    probe.add_argument("--samples", type=int, default=200, help="stage-1 samples to score (default 200)")
    probe.add_argument("--seed", type=int, default=0)
    probe.add_argument("--camera", default=None, help="default: the checkpoint's")
    probe.add_argument("--json", help="also write the numbers to this file")
    probe.add_argument("--no-progress", action="store_true")
    probe.set_defaults(func=_probe_image)
