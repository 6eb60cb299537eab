"""Control-step latency of intentionvla vs ecot vs action-only, in-process and over the
websocket server, with the breakdown (vision+prefill, decode, query pass, denoising,
serialization).

    python benchmarks/latency.py [--policy CKPT ...] [--json OUT] [--requests 20]

Without --policy it builds three random-init tiny checkpoints of the same size (same
backbone, queries, DiT; only policy_type differs) and measures all three. One request =
one control step that re-plans with fresh reasoning (the worst case of the refresh
policy); `reuse` rows measure a request that reuses the previous reasoning.

JSON: {policy_name: {"p50_s", "p95_s", "breakdown": {...}, "websocket": {...},
"reuse_reasoning": {...}, "env": {...}}} where p50_s/p95_s are in-process per control step.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from intentionvla.serve import protocol
from intentionvla.serve.client import PolicyClient
from intentionvla.serve.server import ServerConfig, ServerThread

POLICY_TYPES = ("intentionvla", "ecot", "action-only")
STAGES = ("vision_prefill_s", "decode_s", "query_s", "denoise_s")


def build_tiny_checkpoints(out_dir: Path, seed: int = 0) -> dict[str, Path]:
    """Three random-init tiny checkpoints that differ only in policy_type."""
    from intentionvla.model.checkpoint import save_policy
    from intentionvla.model.normalization import FeatureStats, Normalizer
    from intentionvla.model.presets import build_tiny_policy

    action = FeatureStats(min=np.array([-0.05] * 3 + [-0.2] * 3 + [0.0]), max=np.array([0.05] * 3 + [0.2] * 3 + [1.0]),
                          mean=np.zeros(7), std=np.ones(7))
    state = FeatureStats(min=np.array([-0.6, -0.6, 0.0, -3.2, -3.2, -3.2, 0.0]),
                         max=np.array([0.6, 0.6, 0.6, 3.2, 3.2, 3.2, 1.0]), mean=np.zeros(7), std=np.ones(7))
    paths = {}
    for policy_type in POLICY_TYPES:
        policy = build_tiny_policy(policy_type, seed=seed)
        paths[policy_type] = save_policy(policy, out_dir / policy_type,
                                         Normalizer({"action": action, "state": state}))
    return paths


def observation(rng: np.random.Generator, size: int = 224) -> dict:
    return {"image": rng.integers(0, 256, (size, size, 3), dtype=np.uint8),
            "instruction": "I am thirsty, could you help me?",
            "state": np.array([0.3, 0.0, 0.2, 0.0, 0.0, 0.0, 1.0], np.float32)}


def percentiles(samples: list[float]) -> dict[str, float]:
    p50, p95 = np.percentile(np.asarray(samples), [50, 95])
    return {"p50_s": float(p50), "p95_s": float(p95)}


def measure_in_process(engine, obs_list: list[dict], warmup: int) -> tuple[list[float], dict, list[float]]:
    """(per-request seconds, median stage breakdown, reuse-reasoning seconds)."""
    for obs in obs_list[:warmup]:
        engine.infer(obs["image"], obs["instruction"], obs["state"])
    totals, stages, reuse = [], {k: [] for k in STAGES}, []
    for obs in obs_list:
        start = time.perf_counter()
        result = engine.infer(obs["image"], obs["instruction"], obs["state"])
        totals.append(time.perf_counter() - start)
        for k in STAGES:
            stages[k].append(float(result.timing.get(k, 0.0)))
        start = time.perf_counter()
        engine.infer(obs["image"], obs["instruction"], obs["state"], reasoning=result.reasoning)
        reuse.append(time.perf_counter() - start)
    # Serialization of one request and one reply (both directions, in-process).
    reply = {"actions": np.asarray(result.actions, np.float32), "reasoning": result.reasoning,
             "timing": dict(result.timing)}
    start = time.perf_counter()
    for _ in range(10):
        protocol.unpack(protocol.pack(obs_list[0]))
        protocol.unpack(protocol.pack(reply))
    breakdown = {k: float(np.median(v)) for k, v in stages.items()}
    breakdown["serialization_s"] = (time.perf_counter() - start) / 10
    breakdown["reasoning_tokens"] = len(getattr(result, "reasoning_ids", []))
    return totals, breakdown, reuse


def measure_websocket(engine, obs_list: list[dict], warmup: int) -> dict:
    with ServerThread(engine, ServerConfig(port=0)) as server, PolicyClient(server.url) as client:
        for obs in obs_list[:warmup]:
            client.infer(obs)
        roundtrip, overhead = [], []
        for obs in obs_list:
            reply = client.infer(obs)
            roundtrip.append(client.last_roundtrip_s)
            overhead.append(client.last_roundtrip_s - reply["server_timing"]["infer_ms"] / 1e3)
    return {**percentiles(roundtrip), "overhead_p50_s": float(np.median(overhead))}


def print_row(name: str, entry: dict) -> None:
    b, ws = entry["breakdown"], entry.get("websocket")
    print(f"{name:>24}: in-process p50 {entry['p50_s'] * 1e3:7.1f} ms p95 {entry['p95_s'] * 1e3:7.1f} ms"
          + (f" | websocket p50 {ws['p50_s'] * 1e3:7.1f} ms p95 {ws['p95_s'] * 1e3:7.1f} ms" if ws else "")
          + f" | {b['reasoning_tokens']:3d} tok | "
          + " ".join(f"{k[:-2]} {b[k] * 1e3:.1f}" for k in (*STAGES, "serialization_s")), flush=True)


def benchmark(paths: dict[str, Path], requests: int, warmup: int, seed: int) -> dict:
    """Per policy: the checkpoint as it decodes, plus `full_budget` (stop tokens ignored,
    so decoding runs to the policy's reasoning-token budget: the fixed worst case, and
    the only meaningful decode length for a random-init checkpoint)."""
    from intentionvla.infer.engine import InferenceEngine

    rng = np.random.default_rng(seed)
    obs_list = [observation(rng) for _ in range(max(requests, warmup))]
    results = {}
    for name, path in paths.items():
        engine = InferenceEngine.from_checkpoint(path, device="cpu")
        totals, breakdown, reuse = measure_in_process(engine, obs_list[:requests], warmup)
        results[name] = {**percentiles(totals), "breakdown": breakdown,
                         "websocket": measure_websocket(engine, obs_list[:requests], warmup),
                         "reuse_reasoning": percentiles(reuse), "requests": requests,
                         "checkpoint": str(path), "max_reasoning_tokens": engine.max_reasoning_tokens}
        print_row(name, results[name])
        if not engine.max_reasoning_tokens:  # nothing to decode: the same numbers
            results[name]["full_budget"] = {k: results[name][k] for k in ("p50_s", "p95_s", "breakdown", "websocket")}
            continue
        engine.stop_ids = frozenset()  # decode the whole budget
        totals, breakdown, _ = measure_in_process(engine, obs_list[:requests], warmup)
        results[name]["full_budget"] = {**percentiles(totals), "breakdown": breakdown,
                                        "websocket": measure_websocket(engine, obs_list[:requests], warmup)}
        print_row(f"{name} (full budget)", results[name]["full_budget"])
    return results


def report_ratios(results: dict) -> dict:
    ratios = {}
    for mode in ("as_decoded", "full_budget"):
        p50 = {name: (entry if mode == "as_decoded" else entry["full_budget"])["p50_s"]
               for name, entry in results.items()}
        if {"intentionvla", "action-only"} <= p50.keys():
            r = ratios[f"intentionvla_over_action_only_{mode}"] = p50["intentionvla"] / p50["action-only"]
            print(f"[{mode}] intentionvla / action-only = {r:.2f}x (target <= 1.5x)")
        if {"intentionvla", "ecot"} <= p50.keys():
            r = ratios[f"ecot_over_intentionvla_{mode}"] = p50["ecot"] / p50["intentionvla"]
            print(f"[{mode}] ecot / intentionvla = {r:.2f}x (target >= 10x)")
    return ratios


REFRESH_SETTINGS = ((1, None), (1, 8), (4, None), (4, 8), (4, 16))  # (steps_per_chunk, refresh_every)


def refresh_sweep(path: Path, task: str, episodes: int, max_steps: int) -> dict:
    """Closed-loop sim rollouts over the websocket for each refresh setting: request
    latency, server time per control step, reasoning refreshes and success rate."""
    from intentionvla.infer.engine import InferenceEngine
    from intentionvla.serve.rollout import run_episode

    engine = InferenceEngine.from_checkpoint(path, device="cpu")
    rows = {}
    with ServerThread(engine, ServerConfig(port=0)) as server, PolicyClient(server.url) as client:
        for steps_per_chunk, refresh_every in REFRESH_SETTINGS:
            runs = [run_episode(client, task, seed, steps_per_chunk, refresh_every, max_steps)[0]
                    for seed in range(episodes)]
            key = f"chunk{steps_per_chunk}_refresh{refresh_every or 'each'}"
            rows[key] = {
                "steps_per_chunk": steps_per_chunk, "refresh_every": refresh_every,
                "request_p50_s": float(np.median([r["request_p50_s"] for r in runs])),
                "mean_step_s": float(np.mean([r["mean_step_s"] for r in runs])),
                "fresh_per_request": float(np.sum([r["fresh_reasonings"] for r in runs])
                                           / np.sum([r["requests"] for r in runs])),
                "success_rate": float(np.mean([r["success"] for r in runs])), "episodes": episodes,
            }
            r = rows[key]
            print(f"{key:>20}: request p50 {r['request_p50_s'] * 1e3:6.1f} ms, per control step "
                  f"{r['mean_step_s'] * 1e3:6.1f} ms, fresh reasoning on {r['fresh_per_request']:.0%} of "
                  f"requests, success {r['success_rate']:.0%} ({episodes} episodes)", flush=True)
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--policy", nargs="*", type=Path, default=None,
                        help="checkpoint dir(s); default: build tiny random-init checkpoints of the 3 types")
    parser.add_argument("--json", type=Path, default=None, help="write results here")
    parser.add_argument("--requests", type=int, default=20)
    parser.add_argument("--warmup", type=int, default=2)
    parser.add_argument("--threads", type=int, default=1, help="torch threads (1 = steady on shared CPUs)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--refresh-sweep", metavar="TASK", default=None,
                        help="also run closed-loop sim rollouts of the intentionvla policy for each "
                        "reasoning-refresh setting (latency and success)")
    parser.add_argument("--episodes", type=int, default=2, help="rollouts per refresh setting")
    parser.add_argument("--max-steps", type=int, default=40, help="control steps per rollout")
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    os.environ.setdefault("HF_HUB_OFFLINE", "1")
    with tempfile.TemporaryDirectory(prefix="latency-") as tmp:
        if args.policy:
            from intentionvla.model.checkpoint import read_config

            paths = {read_config(p)[0].policy_type: p for p in args.policy}
        else:
            print("building tiny random-init checkpoints (intentionvla, ecot, action-only) ...", flush=True)
            paths = build_tiny_checkpoints(Path(tmp), args.seed)
        results = benchmark(paths, args.requests, args.warmup, args.seed)
        ratios = report_ratios(results)
        if args.refresh_sweep and "intentionvla" in paths:
            results["intentionvla"]["refresh_sweep"] = refresh_sweep(
                paths["intentionvla"], args.refresh_sweep, args.episodes, args.max_steps)
    if args.json is not None:
        from intentionvla.data.atomic import write_json

        env = {"ratios": ratios, "machine": platform.processor() or platform.machine(),
               "cpu_count": os.cpu_count(), "torch_threads": args.threads, "torch": torch.__version__}
        write_json(args.json, {name: {**entry, "env": env} for name, entry in results.items()})
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
