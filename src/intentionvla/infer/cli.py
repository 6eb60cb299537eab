"""`intentionvla infer`: run a checkpoint on one dataset frame and print what it does.

    intentionvla infer --policy CKPT --dataset DIR --episode E --frame F [--json]
                       [--objects phone,cup] [--free-decoding]

Only the config is built at registration: the engine (torch, transformers) loads when
the command runs, so `intentionvla --help` stays fast.
"""
from __future__ import annotations

import sys
from dataclasses import dataclass
from typing import Any, Literal

from intentionvla.core.run_config import add_command
from intentionvla.core.schema import CAMERA


@dataclass
class InferConfig:
    """Prints the reasoning, the action chunk and the timing breakdown."""

    policy: str  # checkpoint directory (config.json, model.safetensors, ...)
    dataset: str  # LeRobot v3.0 dataset directory
    episode: int = 0
    frame: int = 0
    camera: str = CAMERA  # camera name
    instruction: str | None = None  # override the episode's instruction
    reasoning: str | None = None  # reuse this reasoning instead of decoding one
    objects: str | None = None  # object names (comma-separated) of the compact-reasoning grammar (None: the checkpoint's vocabulary, if it has one)
    free_decoding: bool = False  # plain greedy decoding instead of decoding under the compact-reasoning grammar
    device: str = "cpu"
    dtype: Literal["float32", "bfloat16", "float16"] | None = None  # backbone dtype (None: the checkpoint's)
    seed: int = 0  # diffusion noise seed
    warmup: int = 0  # throw-away runs first, for steady timings
    json: bool = False  # print one JSON object instead of text


def register(subparsers) -> None:
    add_command(subparsers, "infer", "run a policy checkpoint on one dataset frame", run, InferConfig)


def run(args: InferConfig) -> int:
    import numpy as np

    from intentionvla.core.atomic import strict_json
    from intentionvla.data.lerobot_v3 import LeRobotV3Dataset

    from .engine import InferenceEngine

    dataset = LeRobotV3Dataset(args.dataset)
    try:
        item = dataset.frame(args.episode, args.frame)
    except IndexError as exc:  # the top-level CLI reports ValueError as one clear line
        raise ValueError(str(exc)) from exc
    image_key = f"observation.images.{args.camera}"
    if image_key not in item:
        raise ValueError(f"no camera {args.camera!r} in {args.dataset}; cameras: {dataset.camera_keys}")
    instruction = args.instruction or dataset.episode_meta(args.episode).get("instruction") or item["task"]
    state = item.get("observation.state")

    grammar = {"constrained": False} if args.free_decoding else {}
    if args.objects:
        grammar["reasoning_objects"] = _objects(args.objects)
    engine = InferenceEngine.from_checkpoint(args.policy, device=args.device, dtype=args.dtype, **grammar)
    engine.warmup(args.warmup)
    result = engine.infer(item[image_key], instruction, state, reasoning=args.reasoning, seed=args.seed)
    recorded = _recorded_chunk(dataset, args.episode, args.frame, len(result.chunk))
    report = {
        "policy": str(args.policy),
        "policy_type": engine.config.policy_type,
        "episode": args.episode,
        "frame": args.frame,
        "instruction": instruction,
        "reasoning": result.reasoning,
        "stop_reason": result.stop_reason,
        "constrained": engine.constrained,
        "decode_steps": result.decode_steps,
        # in the recorded convention (a relative policy's targets as the deltas that reach them)
        "actions": result.chunk.actions.tolist(),
        "recorded_actions": recorded.tolist(),
        "timing": result.timing,
    }
    print(strict_json(report) if args.json else _as_text(report))
    if not np.isfinite(np.asarray(report["actions"], dtype=np.float64)).all():  # printed for a look, never a success
        print("error: the policy produced a non-finite action (NaN or inf): the checkpoint's weights or "
              "normalization are broken", file=sys.stderr)
        return 1
    return 0


def _objects(spec: str) -> list[str]:
    """--objects: comma-separated names."""
    names = [n.strip() for n in spec.split(",") if n.strip()]
    if not names:
        raise ValueError(f"--objects needs comma-separated object names, got {spec!r}")
    return names


def _recorded_chunk(dataset: Any, episode: int, frame: int, horizon: int) -> Any:
    """The dataset's own actions (h, 7) for frames F..F+H-1 (shorter at the episode's end)."""
    import numpy as np

    actions = dataset.episode_frames(episode)["action"]
    return np.asarray(actions[frame : frame + horizon], dtype=np.float32)


def _as_text(report: dict[str, Any]) -> str:
    import numpy as np

    np.set_printoptions(precision=4, suppress=True, linewidth=120)
    actions, recorded = np.array(report["actions"]), np.array(report["recorded_actions"])
    lines = [
        f"policy      {report['policy']} ({report['policy_type']})",
        f"frame       episode {report['episode']} frame {report['frame']}",
        f"instruction {report['instruction']}",
        (f"reasoning   {report['reasoning']!r} ({report['stop_reason']}, "
         f"{'grammar' if report['constrained'] else 'free'}, {report['decode_steps']} decode steps)"),
        "actions     [dx dy dz droll dpitch dyaw gripper], one row per step:",
        str(actions),
    ]
    if len(recorded):
        error = np.abs(actions[: len(recorded)] - recorded).mean(axis=0)
        lines += ["recorded-action mean |error| per dimension:", str(error)]
    timing = report["timing"]
    lines.append("timing (ms)  " + "  ".join(f"{k.removesuffix('_s')} {v * 1e3:.1f}" for k, v in timing.items()))
    return "\n".join(lines)
