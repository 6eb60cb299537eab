"""`intentionvla ladder`: where does a failure live? Train and evaluate each rung of the
diagnostic ladder (privileged state -> frozen vision -> full policy) on the same data,
action expert and evaluation harness, and write one JSON."""
from __future__ import annotations

import argparse
from dataclasses import fields

from intentionvla.model.action_space import ACTION_SPACES
from intentionvla.model.configuration_intentionvla import POSE_SELECTORS


def positive_int(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1, got {text}")
    return value


def register(subparsers: argparse._SubParsersAction) -> None:
    from .rung import VISION_HEADS
    from .run import LadderConfig

    d = LadderConfig(out="")
    p = subparsers.add_parser("ladder", help="diagnostic ladder: train and evaluate rung 0 (privileged state) and up",
                              description=__doc__)
    p.add_argument("--out", required=True, help="folder for the dataset (when recorded), rungs and eval logs")
    p.add_argument("--dataset", help="LeRobot v3.0 dataset with observation.environment_state "
                                     "(default: record <out>/dataset with the scripted expert)")
    p.add_argument("--episodes-per-task", type=positive_int, default=d.episodes_per_task,
                   help="demonstrations per in-distribution task when recording")
    p.add_argument("--action-noise", type=float, default=d.action_noise,
                   help="when recording: std (m) of noise injected into executed actions (DART)")
    p.add_argument("--rungs", default=",".join(d.rungs),
                   help="comma separated: privileged (rung 0), vision (rung 1), full (rung 2)")
    p.add_argument("--trials", type=positive_int, default=d.trials, help="rollouts per task and suite")
    p.add_argument("--suites", default=",".join(d.suites), help="evaluation suites, comma separated")
    p.add_argument("--seed", type=int, default=d.seed, help="seed of recording, training and evaluation")
    p.add_argument("--steps", type=positive_int, default=d.steps, help="optimizer steps per rung")
    p.add_argument("--batch-size", type=positive_int, default=d.batch_size)
    p.add_argument("--lr", type=float, default=d.lr)
    p.add_argument("--warmup-steps", type=int, default=d.warmup_steps)
    p.add_argument("--n-noise-samples", type=positive_int, default=d.n_noise_samples)
    p.add_argument("--action-space", choices=ACTION_SPACES, default=d.action_space,
                   help="what a chunk step means: 'delta' = per-step pose changes (the paper's), 'relative' = "
                        "targets relative to the chunk's observation, executed against the measured position")
    p.add_argument("--ddim-init-noise", type=float, default=d.ddim_init_noise,
                   help="scale of the noise DDIM starts from: 1 samples the learned distribution, 0 is "
                        "deterministic (the chunk nearest the demonstrations' mean)")
    p.add_argument("--steps-per-chunk", type=positive_int, default=d.steps_per_chunk,
                   help="actions executed per policy call")
    p.add_argument("--curve-steps", default="", help="comma separated step counts: success against training steps "
                   "(snapshots taken while training)")
    p.add_argument("--curve-chunks", default="", help="comma separated: success against steps executed per chunk")
    p.add_argument("--curve-trials", type=positive_int, default=d.curve_trials, help="rollouts per task for curves")
    p.add_argument("--workers", type=positive_int, default=d.workers, help="evaluation processes")
    p.add_argument("--pose-noise", type=float, default=d.pose_noise, metavar="M",
                   help="rung 0's evaluation: std (m) of noise on the true object positions (a localizer's error)")
    p.add_argument("--yaw-noise", type=float, default=d.yaw_noise, metavar="RAD",
                   help="rung 0's evaluation: std (rad) of noise on the true object yaws")
    p.add_argument("--record-workers", type=positive_int, default=d.record_workers)
    p.add_argument("--preset", choices=("tiny", "small"), default=d.preset, help="rung 2's VLM backbone")
    p.add_argument("--lm-layers", type=int, default=d.lm_layers,
                   help="rung 2, small preset: keep the pretrained LM's first N decoder layers (0: all)")
    p.add_argument("--stage1-steps", type=positive_int, default=d.stage1_steps, help="rung 2: stage-1 steps")
    p.add_argument("--stage1-batch-size", type=positive_int, default=d.stage1_batch_size)
    p.add_argument("--stage1-lr", type=float, default=d.stage1_lr)
    p.add_argument("--lora", action="store_true", help="rung 2: stage 1 trains LoRA adapters, not the whole LM")
    p.add_argument("--mixed-precision", choices=("no", "bf16"), default=d.mixed_precision,
                   help="rung 2's training: bf16 autocast (fast on CPUs with AMX)")
    p.add_argument("--no-state", dest="use_state", action="store_false",
                   help="rung 2: no robot-state token to the DiT (rungs 0 and 1 always read the state)")
    p.add_argument("--object-poses", action="store_true",
                   help="rung 2: the policy's object_poses head (objects the VLM's queries name, located in the "
                        "stride-8 map by a head trained on the recorded poses; not in the paper)")
    p.add_argument("--estimated-poses", type=float, default=d.estimated_poses,
                   help="rung 2 with --object-poses: share of stage-2 samples whose DiT reads the localizer's "
                        "estimate instead of the true poses")
    p.add_argument("--pose-selector", choices=POSE_SELECTORS, default=d.pose_selector,
                   help="rung 2 with --object-poses: what names the objects, the prompt's last hidden state "
                        "or the query states (docs/training.md)")
    p.add_argument("--vision-layer", type=int, default=d.vision_layer,
                   help="rung 1: the frozen MobileNetV2 block read (18: 1280 channels at stride 32; 6: 32 at stride 8)")
    p.add_argument("--vision-head", choices=VISION_HEADS, default=d.vision_head,
                   help="rung 1: queries attend to the image tokens; a conv head gives spatial-softmax keypoints "
                        "(both trained by the action loss); or a localizer, trained on the true poses, estimates "
                        "them for rung 0's condition")
    p.add_argument("--json", help="write the ladder report here")
    p.add_argument("--no-progress", action="store_true")
    p.set_defaults(func=run)


def _ints(text: str) -> list[int]:
    values = [int(t) for t in text.split(",") if t.strip()]
    if any(v < 1 for v in values):
        raise ValueError(f"curve values must be >= 1, got {text!r}")
    return values


def run(args) -> int:
    from .run import LadderConfig, format_report, run_ladder

    names = {f.name for f in fields(LadderConfig)}
    values = {k: v for k, v in vars(args).items() if k in names}
    values.update(rungs=args.rungs.split(","), suites=args.suites.split(","), progress=not args.no_progress,
                  curve_steps=_ints(args.curve_steps), curve_chunks=_ints(args.curve_chunks))
    report = run_ladder(LadderConfig(**values), args.json)
    print(format_report(report))
    return 0
