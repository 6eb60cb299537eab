"""`intentionvla sim rollout --server ws://HOST:PORT --task T`: one closed-loop episode of
the simulator driven by a policy server, through eval's own episode loop and chunk
executor (eval.runner.run_trial), so it is the episode `intentionvla eval` would run on
the same checkpoint and seed.
"""
from __future__ import annotations

import os
import sys
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from intentionvla.eval.remote import RemotePolicy


@dataclass
class RolloutConfig:
    """One closed-loop simulator episode driven by a policy server."""

    server: str  # policy server address, ws://HOST:PORT
    task: str  # task id (see `intentionvla sim tasks`)
    seed: int = 0
    steps_per_chunk: int | None = None  # actions executed from each chunk before asking again (None: what the server recommends, its checkpoint's; else the whole chunk)
    refresh_every: int | None = None  # decode fresh reasoning only every K control steps, reusing the last one in between (None: every chunk)
    max_steps: int | None = None  # None: the task's time limit
    api_key: str | None = None  # or set INTENTIONVLA_API_KEY
    instruction: str | None = None  # override the task's instruction
    video: str | None = None  # write the front camera as MP4
    json: str | None = None  # write the episode summary as JSON


def run_episode(policy: RemotePolicy, task: str, seed: int = 0, steps_per_chunk: int | None = None,
                refresh_every: int | None = None, max_steps: int | None = None,
                instruction: str | None = None, video_dir: str | None = None) -> dict[str, Any]:
    """One episode of a policy server on `task` with env seed `seed`; returns eval's trial
    record plus the request timing and what the server says it serves. steps_per_chunk
    None: the server's recommendation (eval.policy.steps_per_chunk_for)."""
    from intentionvla.eval.policy import steps_per_chunk_for
    from intentionvla.eval.runner import RolloutSettings, TrialSpec, make_env, run_trial
    from intentionvla.sim.tasks import get_task

    entry = get_task(task)
    text = instruction or entry.direct
    spec = TrialSpec(0, "rollout", task, text, entry.kind_of(text) or "unseen", 0, seed)
    served = policy.client.metadata.get("policy", {})
    steps_per_chunk, steps_from = steps_per_chunk_for(policy.name, steps_per_chunk, served=served)
    settings = RolloutSettings(steps_per_chunk=steps_per_chunk, max_steps=max_steps, video_dir=video_dir,
                               refresh_every=refresh_every)
    env = make_env()
    start = time.perf_counter()
    try:
        record = run_trial(policy, env, spec, settings)
    finally:
        env.close()
    roundtrip = np.asarray(policy.roundtrip_s or [0.0])
    return {**record, "wall_s": time.perf_counter() - start, "steps_per_chunk": steps_per_chunk,
            "steps_per_chunk_from": steps_from, "refresh_every": refresh_every,
            "request_p50_s": float(np.percentile(roundtrip, 50)),
            "mean_step_s": float(roundtrip.sum() / max(record["steps"], 1)),
            "request_p95_s": float(np.percentile(roundtrip, 95)),
            "server": served}


def main(args: RolloutConfig) -> int:
    import shutil
    import tempfile
    from pathlib import Path

    from intentionvla.core.atomic import write_json
    from intentionvla.eval.remote import RemotePolicy
    from intentionvla.eval.runner import video_name
    from intentionvla.client import ServerError

    api_key = args.api_key or os.environ.get("INTENTIONVLA_API_KEY")
    try:
        policy = RemotePolicy(args.server, api_key=api_key)
    except ConnectionError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    try:
        with policy, tempfile.TemporaryDirectory() as videos:
            summary = run_episode(policy, args.task, args.seed, args.steps_per_chunk, args.refresh_every,
                                  args.max_steps, args.instruction, videos if args.video else None)
            if args.video:
                made = Path(videos) / video_name("rollout", args.task, args.seed, summary["success"])
                Path(args.video).parent.mkdir(parents=True, exist_ok=True)
                shutil.move(made, args.video)
    except (ConnectionError, ServerError, RuntimeError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    executed = f"{summary['steps_per_chunk']} steps per chunk" if summary["steps_per_chunk"] else "whole chunks"
    print(f"{summary['task']} seed {summary['seed']}: {'success' if summary['success'] else 'failure'} "
          f"after {summary['steps']} steps of {executed} ({summary['steps_per_chunk_from']}), "
          f"{summary['inference_calls']} requests "
          f"({summary['fresh_reasonings']} fresh reasonings), request p50 "
          f"{summary['request_p50_s'] * 1e3:.1f} ms, p95 {summary['request_p95_s'] * 1e3:.1f} ms")
    if args.video:
        print(f"video: {args.video}")
    if args.json is not None:
        write_json(args.json, summary)
        print(f"summary: {args.json}")
    return 0
