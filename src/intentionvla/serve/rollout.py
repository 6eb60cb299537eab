"""`intentionvla sim rollout --server ws://HOST:PORT --task T`: one closed-loop episode of
the simulator driven by a remote policy server, through the action-chunk broker.

The simulator package wires the argparse under `sim` with `add_arguments(parser)` and
calls `main(args)`.
"""
from __future__ import annotations

import argparse
import sys
import time

import numpy as np

from intentionvla.core.schema import CAMERA, CONTROL_FPS
from intentionvla.serve.broker import ChunkBroker
from intentionvla.serve.client import PolicyClient, ServerError

MAX_STEPS_CAP = 10_000  # a guard; the environment truncates at the task's time limit


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--server", required=True, help="policy server address, ws://HOST:PORT")
    parser.add_argument("--task", required=True, help="task id (see `intentionvla sim tasks`)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--steps-per-chunk", type=int, default=None,
                        help="actions executed from each chunk before asking again (default: all)")
    parser.add_argument("--refresh-every", type=int, default=None,
                        help="decode fresh reasoning only every K control steps, reusing the last "
                        "one in between (default: every chunk)")
    parser.add_argument("--max-steps", type=int, default=None, help="default: the task's time limit")
    parser.add_argument("--api-key", default=None, help="or set INTENTIONVLA_API_KEY")
    parser.add_argument("--instruction", default=None, help="override the task's instruction")
    parser.add_argument("--video", default=None, help="write the front camera as MP4")
    parser.add_argument("--json", default=None, help="write the episode summary as JSON")


def run_episode(client: PolicyClient, task: str, seed: int = 0, steps_per_chunk: int | None = None,
                refresh_every: int | None = None, max_steps: int | None = None,
                instruction: str | None = None, record_video: bool = False) -> tuple[dict, np.ndarray | None]:
    """Run one episode (until success, the task's time limit or `max_steps`); return
    (summary, front frames (T, H, W, 3) or None)."""
    from intentionvla.sim.env import IntentionSimEnv

    env = IntentionSimEnv()
    try:
        options = {"task": task} if instruction is None else {"task": task, "instruction": instruction}
        obs, info = env.reset(seed=seed, options=options)
        broker = ChunkBroker(client, steps_per_chunk, refresh_every)
        frames = [obs["images"][CAMERA]] if record_video else None
        start, steps, success = time.perf_counter(), 0, bool(info.get("success", False))
        limit = max_steps if max_steps is not None else MAX_STEPS_CAP
        while steps < limit and not success:
            action = broker.act({"image": obs["images"][CAMERA], "instruction": info["instruction"],
                                 "state": np.asarray(obs["state"], np.float32)})
            obs, _, terminated, truncated, info = env.step(action)
            steps += 1
            success = bool(info.get("success", False))
            if frames is not None:
                frames.append(obs["images"][CAMERA])
            if terminated or truncated:
                break
    finally:
        env.close()
    stats = broker.stats
    roundtrip = np.asarray(stats.roundtrip_s) if stats.roundtrip_s else np.zeros(1)
    summary = {
        "task": task, "seed": seed, "instruction": info["instruction"], "success": success,
        "steps": steps, "wall_s": time.perf_counter() - start,
        "steps_per_chunk": steps_per_chunk, "refresh_every": refresh_every,
        "requests": stats.requests, "fresh_reasonings": stats.fresh_reasonings,
        "request_p50_s": float(np.percentile(roundtrip, 50)),
        "request_p95_s": float(np.percentile(roundtrip, 95)),
        "mean_step_s": float(roundtrip.sum() / max(steps, 1)),
        "reasonings": stats.reasonings,
        "server": client.metadata.get("policy", {}),
    }
    return summary, (np.stack(frames) if frames is not None else None)


def main(args: argparse.Namespace) -> int:
    import os

    from intentionvla.core.atomic import write_json
    from intentionvla.core.video import write_mp4

    api_key = args.api_key or os.environ.get("INTENTIONVLA_API_KEY")
    try:
        with PolicyClient(args.server, api_key=api_key) as client:
            summary, frames = run_episode(
                client, args.task, args.seed, args.steps_per_chunk, args.refresh_every,
                args.max_steps, getattr(args, "instruction", None), record_video=args.video is not None)
    except (ConnectionError, ServerError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    print(f"{summary['task']} seed {summary['seed']}: {'success' if summary['success'] else 'failure'} "
          f"after {summary['steps']} steps, {summary['requests']} requests "
          f"({summary['fresh_reasonings']} fresh reasonings), request p50 "
          f"{summary['request_p50_s'] * 1e3:.1f} ms, p95 {summary['request_p95_s'] * 1e3:.1f} ms")
    if args.video is not None:
        write_mp4(args.video, frames, fps=CONTROL_FPS)
        print(f"video: {args.video}")
    if args.json is not None:
        write_json(args.json, summary)
        print(f"summary: {args.json}")
    return 0
