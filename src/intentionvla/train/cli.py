"""`intentionvla train stage1|stage2`: the two training stages (see docs/training.md);
`localizer`: an object_poses policy's localizer refined on its own rollouts (train.pose_head;
`train collect-poses`, which collects them, is eval's: eval/cli.py).

The same command runs on one process or under `torchrun` / `accelerate launch` (DDP).
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path

from intentionvla.core.run_config import add_command, comma_separated, command_line, parse, pop_config


def _stage1(argv: list[str]) -> int:
    from .stage1 import Stage1Config, run_stage1

    return _report(1, run_stage1(parse(Stage1Config, argv, "intentionvla train stage1")))


def _stage2(argv: list[str]) -> int:
    from .stage2 import Stage2Config, run_stage2

    return _report(2, run_stage2(parse(Stage2Config, argv, "intentionvla train stage2")))


def _localizer(argv: list[str]) -> int:
    from .pose_head import LocalizerConfig, refine_localizer

    result = refine_localizer(parse(LocalizerConfig, argv, "intentionvla train localizer"))
    loss = result.losses[-1] if result.losses else float("nan")
    print(f"localizer: {result.step} steps, final loss {loss:.4f}")
    return 0


@dataclass
class ResumeConfig:
    """Continue an interrupted stage-1 or stage-2 run from its checkpoint: every setting is
    the one the run saved (config.json `extra.train`); only these may change."""

    out: str  # the run's checkpoint dir
    steps: int | None = None  # a new total number of steps (None: the run's own)
    progress: bool = True  # progress bars
    allow_dataset_change: bool = False  # go on although the dataset's content changed since the run started


def _resume(argv: list[str]) -> int:
    from intentionvla.core.atomic import read_json
    from intentionvla.core.run_config import from_dict

    from .stage1 import Stage1Config, run_stage1
    from .stage2 import Stage2Config, run_stage2

    args = parse(ResumeConfig, argv, "intentionvla train resume")
    config_file = Path(args.out) / "config.json"
    if not config_file.is_file():
        raise FileNotFoundError(f"{config_file} not found: {args.out} holds no saved checkpoint to resume from "
                                f"(a run leaves one every --save-every steps)")
    extra = read_json(config_file, "checkpoint config").get("extra") or {}
    stage, saved = extra.get("stage"), extra.get("train")
    if stage not in (1, 2) or not isinstance(saved, dict):
        raise ValueError(f"{config_file} holds no saved training config (extra.stage, extra.train): "
                         f"not a checkpoint `intentionvla train` wrote")
    cls, run = (Stage1Config, run_stage1) if stage == 1 else (Stage2Config, run_stage2)
    cfg = from_dict(cls, {**saved, "out": args.out, "resume": True, "overwrite": False, "stop_after": None,
                          "progress": args.progress, "allow_dataset_change": args.allow_dataset_change,
                          **({"steps": args.steps} if args.steps is not None else {})})
    print(f"resuming: {command_line(f'intentionvla train stage{stage}', cfg)}")
    return _report(stage, run(cfg))


def _report(stage: int, result) -> int:
    loss = result.losses[-1] if result.losses else float("nan")
    print(f"stage {stage}: {result.step} steps, final loss {loss:.4f}, {result.samples_per_s:.1f} samples/s")
    return 0


@dataclass
class ProbeImageConfig:
    """How much a trained VLM relies on the image: the cross-entropy of its stage-1 targets
    with the true, a shuffled and a blank frame."""

    policy: str  # a stage-1 or stage-2 checkpoint
    dataset: str  # annotated LeRobot v3.0 dataset
    samples: int = 200  # stage-1 samples to score
    seed: int = 0
    camera: str | None = None  # None: the checkpoint's
    json: str | None = None  # also write the numbers to this file
    progress: bool = True  # a progress bar


@dataclass(kw_only=True)
class FramesConfig:
    """A localizer's training frames (`train localizer`), collected with an object_poses policy."""

    policy: str  # an object_poses policy checkpoint
    out: str  # the frames file to write (.safetensors)
    progress: bool = True  # a progress bar


@dataclass(kw_only=True)
class CollectPosesConfig(FramesConfig):
    """Roll an object_poses policy out and keep its frames with the true poses (for `train
    localizer`)."""

    suites: comma_separated(str) = field(default_factory=lambda: ["id-direct", "id-intention"])  # suites to roll out (by default the in-distribution ones)
    trials: int = 6  # rollouts per task
    seed: int = 1  # eval's plan seed (eval's own is 0)
    every: int = 2  # keep every k-th control step


@dataclass(kw_only=True)
class CollectGroundingConfig(FramesConfig):
    """The scripted expert on grounding scenes (other looks of a kind), frames labelled by
    kind (for `train localizer --add-objects --namer text`); of the policy only its frozen
    CNN is used."""

    episodes: int = 420  # grounding scenes
    seed: int | None = None  # scene seed (None: eval.pose_frames.GROUNDING_SEED)
    every: int | None = None  # keep every k-th control step (None: eval.pose_frames.GROUNDING_EVERY)


def _probe_image(args: ProbeImageConfig) -> int:
    from intentionvla.core.atomic import write_json
    from intentionvla.model.checkpoint import load_policy

    from .data import Stage1Dataset
    from .probe import IMAGE_VARIANTS, image_reliance

    policy = load_policy(args.policy).policy
    dataset = Stage1Dataset.from_dataset(args.dataset, policy.config.policy_type,
                                         camera=args.camera or policy.config.camera)
    result = image_reliance(policy, dataset, args.samples, args.seed, progress=args.progress)
    print("cross-entropy per token | " + " | ".join(IMAGE_VARIANTS) + " | samples")
    for kind, row in result.items():
        print(f"{kind:23s} | " + " | ".join(f"{row[v]:.3f}" for v in IMAGE_VARIANTS) + f" | {row['samples']}")
    if args.json:
        write_json(args.json, {"policy": args.policy, "dataset": args.dataset, "seed": args.seed, "formats": result})
    return 0


def _recipe(argv: list[str]) -> int:
    from .recipe import RECIPES, TrainConfig, recipe_fields, run_train

    name, argv = pop_config(argv, RECIPES)
    defaults = TrainConfig(**dataclasses.asdict(RECIPES[name]))
    cfg = parse(TrainConfig, argv, f"intentionvla train [--config {'|'.join(RECIPES)}]", default=defaults)
    recipe_fields(cfg).validate()  # a bad value fails before any work
    print(f"$ {command_line('intentionvla train', cfg, name, defaults)}", flush=True)
    times = run_train(cfg)
    print(f"trained {Path(cfg.out) / 'policy'} (" + ", ".join(f"{k} {v:.0f}" for k, v in times.items()) + ")")
    return 0


def _collect_grounding(args: CollectGroundingConfig) -> int:
    from intentionvla.eval.pose_frames import GROUNDING_EVERY, GROUNDING_SEED, collect_grounding_frames

    seed = GROUNDING_SEED if args.seed is None else args.seed
    every = GROUNDING_EVERY if args.every is None else args.every
    summary = collect_grounding_frames(args.policy, args.episodes, seed, every, args.out, progress=args.progress)
    print(f"{summary['frames']} frames of {summary['rollouts']} grounding scenes ({summary['successes']} "
          f"successes; kinds {', '.join(summary['objects'])}) -> {args.out}")
    return 0


def _collect_poses(args: CollectPosesConfig) -> int:
    from intentionvla.eval.pose_frames import collect_pose_frames

    summary = collect_pose_frames(args.policy, args.suites, args.trials, args.seed, args.every, args.out,
                                  progress=args.progress)
    print(f"{summary['frames']} frames of {summary['rollouts']} rollouts ({summary['successes']} successes) "
          f"-> {args.out}")
    return 0


def register(subparsers) -> dict:
    """`train --config NAME ...` (a named recipe, train.recipe) or `train STAGE ...`."""
    from intentionvla.core.usage import OneLineParser

    stages_parser = OneLineParser(
        prog="intentionvla train", description="train a policy: `intentionvla train --config NAME --dataset DS "
        "--out DIR` runs a named recipe (stage 1, stage 2, any refinement; train.recipe), or one step of it:")
    stages = stages_parser.add_subparsers(dest="stage", metavar="STAGE")
    stages_parser.set_defaults(func=lambda args: (stages_parser.print_help(), 2)[1])

    def dispatch(argv: list[str]) -> int:
        if argv and argv[0].startswith("--") and argv[0] != "--help":  # a recipe's flags, not a step
            return _recipe(argv)
        args = stages_parser.parse_args(argv)
        return args.func(args)

    add_command(subparsers, "train", "train a policy: a named recipe (--config NAME) or one of its steps",
                dispatch)

    add_command(stages, "stage1", "embodied intention reasoning: cross-entropy on the VLM", _stage1)
    add_command(stages, "stage2", "action learning: diffusion on the query features", _stage2)
    add_command(stages, "resume", "continue an interrupted stage-1 or stage-2 run from its saved config", _resume)

    add_command(stages, "localizer", "refine an object_poses policy's localizer on its own rollouts' frames",
                _localizer)
    add_command(stages, "probe-image", "how much a trained VLM relies on the image (CE with true / shuffled / "
                "blank frames)", _probe_image, ProbeImageConfig)
    # the localizer's training data: a policy's rollouts / the expert's grounding scenes
    # (eval.pose_frames, imported when they run: building the parser imports no torch)
    add_command(stages, "collect-poses", "roll an object_poses policy out and keep its frames with the true poses "
                "(for `train localizer`)", _collect_poses, CollectPosesConfig)
    add_command(stages, "collect-grounding", "the scripted expert on grounding scenes (other looks of a kind), "
                "frames labelled by kind (for `train localizer --add-objects --namer text`)", _collect_grounding,
                CollectGroundingConfig)
    return {"train": stages}
