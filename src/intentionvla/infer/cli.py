"""`intentionvla infer`: run a checkpoint on one dataset frame and print what it does.

    intentionvla infer --policy CKPT --dataset DIR --episode E --frame F [--json]
                       [--objects phone,cup] [--free-decoding]

Only argparse is imported at registration: the engine (torch, transformers) loads when
the command runs, so `intentionvla --help` stays fast.
"""
from __future__ import annotations

import argparse
import sys
from typing import Any

from intentionvla.core.schema import CAMERA


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("infer", help="run a policy checkpoint on one dataset frame",
                              description="Prints the reasoning, the action chunk and the timing breakdown.")
    p.add_argument("--policy", required=True, help="checkpoint directory (config.json, model.safetensors, ...)")
    p.add_argument("--dataset", required=True, help="LeRobot v3.0 dataset directory")
    p.add_argument("--episode", type=int, default=0)
    p.add_argument("--frame", type=int, default=0)
    p.add_argument("--camera", default=CAMERA, help="camera name (default: %(default)s)")
    p.add_argument("--instruction", default=None, help="override the episode's instruction")
    p.add_argument("--reasoning", default=None, help="reuse this reasoning instead of decoding one")
    p.add_argument("--objects", default=None,
                   help="object names (comma-separated) of the compact-reasoning grammar (default: the "
                        "checkpoint's vocabulary, if it has one)")
    p.add_argument("--free-decoding", action="store_true",
                   help="plain greedy decoding instead of decoding under the compact-reasoning grammar")
    p.add_argument("--device", default="cpu")
    p.add_argument("--dtype", default=None, choices=["float32", "bfloat16", "float16"],
                   help="backbone dtype (default: the checkpoint's)")
    p.add_argument("--seed", type=int, default=0, help="diffusion noise seed")
    p.add_argument("--warmup", type=int, default=0, help="throw-away runs first, for steady timings")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of text")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from intentionvla.core.atomic import strict_json
    from intentionvla.data.lerobot_v3 import LeRobotV3Dataset

    from .engine import InferenceEngine
    from .policy import chunk_reply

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
    recorded = _recorded_chunk(dataset, args.episode, args.frame, len(result.actions))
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
        "actions": chunk_reply(result, state)["actions"].tolist(),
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
