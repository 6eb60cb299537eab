"""Control-step latency of intentionvla vs ecot vs action-only vs pi0, in-process and over
the websocket server, with the breakdown (vision+prefill, decode, query pass, denoising and
each denoising step: DDIM for the DiT, Euler for pi0; serialization).

    python benchmarks/latency.py [--policy CKPT ...] [--json OUT] [--requests 20] [--preset small --lm-layers 8]

Without --policy it builds one random-init tiny checkpoint per policy type (same backbone;
the same queries and DiT, pi0 its own expert of the same width) and measures all four; `--preset small`
builds them on the pretrained small backbone (random projector, queries and DiT). One request =
one control step that re-plans with fresh reasoning (the worst case of the refresh
policy); `reuse` rows measure a request that reuses the previous reasoning.
`--ecot-vocabulary DATASET` adds the row `ecot-vocabulary`: the same ECoT checkpoint decoding
among the tokens of DATASET's ECoT chains (what stage 1 records for a trained ECoT), so
the two rows' per-token decode cost differs by the LM head's rows read alone.

JSON: {policy_name: {"p50_s", "p95_s", "breakdown": {...}, "websocket": {...},
"reuse_reasoning": {...}, "env": {...}}} where p50_s/p95_s are in-process per control step.
"""
from __future__ import annotations

import argparse
import contextlib
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from intentionvla.core.policy_types import POLICY_TYPES
from intentionvla.client import PolicyClient, protocol
from intentionvla.serve.server import ServerConfig, ServerThread

STAGES = ("vision_prefill_s", "decode_s", "query_s", "denoise_s")


def build_checkpoints(out_dir: Path, seed: int = 0, preset: str = "tiny", lm_layers: int = 0,
                      ecot_vocabulary: Path | None = None) -> dict[str, Path]:
    """One checkpoint per policy type, differing only in it: random-init tiny, or (preset
    "small") the pretrained composite with a random projector and action expert; with
    `ecot_vocabulary` (an annotated dataset) also "ecot-vocabulary", the ECoT checkpoint
    with that dataset's ECoT chains' tokens as its reasoning vocabulary."""
    from intentionvla.model.checkpoint import save_policy
    from intentionvla.model.normalization import FeatureStats, Normalizer
    from intentionvla.model.presets import build_tiny_policy

    action = FeatureStats(min=np.array([-0.05] * 3 + [-0.2] * 3 + [0.0]), max=np.array([0.05] * 3 + [0.2] * 3 + [1.0]),
                          mean=np.zeros(7), std=np.ones(7))
    state = FeatureStats(min=np.array([-0.6, -0.6, 0.0, -3.2, -3.2, -3.2, 0.0]),
                         max=np.array([0.6, 0.6, 0.6, 3.2, 3.2, 3.2, 1.0]), mean=np.zeros(7), std=np.ones(7))
    normalizer = Normalizer({"action": action, "state": state})
    paths = {}
    overrides = {}
    if preset == "small":
        from intentionvla.model import BackboneConfig, SmallBackboneSpec

        overrides = {"backbone": BackboneConfig(preset="small", small=SmallBackboneSpec(lm_layers=lm_layers))}
    for policy_type in POLICY_TYPES:
        policy = build_tiny_policy(policy_type, seed=seed, **overrides)
        paths[policy_type] = save_policy(policy, out_dir / policy_type, normalizer)
        if policy_type == "ecot" and ecot_vocabulary is not None:
            from intentionvla.annotate.formats import reasoning_for
            from intentionvla.train.stage1 import reasoning_vocabulary

            ids = reasoning_vocabulary(policy.tokenizer, reasoning_for(ecot_vocabulary, "ecot").values())
            print(f"ecot-vocabulary: {len(ids)} token ids of {len(policy.tokenizer)}", flush=True)
            paths["ecot-vocabulary"] = save_policy(policy, out_dir / "ecot-vocabulary", normalizer,
                                                   {"reasoning_vocabulary": ids})
    return paths


def observation(rng: np.random.Generator, size: int = 224) -> dict:
    return {"image": rng.integers(0, 256, (size, size, 3), dtype=np.uint8),
            "instruction": "I am thirsty, could you help me?",
            "state": np.array([0.3, 0.0, 0.2, 0.0, 0.0, 0.0, 1.0], np.float32)}


def percentiles(samples: list[float]) -> dict[str, float]:
    p50, p95 = np.percentile(np.asarray(samples), [50, 95])
    return {"p50_s": float(p50), "p95_s": float(p95)}


def serialization_s(obs: dict, result) -> float:
    """Pack + unpack of one request and one reply (what the wire adds on top of inference)."""
    reply = {**result.chunk.wire(), "reasoning": result.reasoning,  # as the server sends it
             "timing": dict(result.timing)}
    start = time.perf_counter()
    for _ in range(10):
        protocol.unpack(protocol.pack(obs))
        protocol.unpack(protocol.pack(reply))
    return (time.perf_counter() - start) / 10


class Samples:
    """Timings of one (policy, decode mode): in-process, reuse-reasoning and websocket."""

    def __init__(self) -> None:
        self.total, self.reuse, self.ws, self.ws_overhead = [], [], [], []
        self.stages = {k: [] for k in STAGES}
        self.tokens: list[int] = []
        self.serialization, self.last = 0.0, None

    def summary(self) -> dict:
        breakdown = {k: float(np.median(v)) for k, v in self.stages.items()}
        breakdown.update(serialization_s=self.serialization, reasoning_tokens=float(np.median(self.tokens)))
        out = {**percentiles(self.total), "breakdown": breakdown,
               "websocket": {**percentiles(self.ws), "overhead_p50_s": float(np.median(self.ws_overhead))}}
        if self.reuse:
            out["reuse_reasoning"] = percentiles(self.reuse)
        return out


def benchmark(paths: dict[str, Path], requests: int, warmup: int, seed: int) -> dict:
    """Per policy: the checkpoint as it decodes, plus `full_budget` (stop tokens ignored,
    so decoding runs to the policy's reasoning-token budget: the fixed worst case, and
    the only meaningful decode length for a random-init checkpoint).

    Requests are interleaved across policies and modes (request i of every policy runs
    before request i+1 of any), so load from other processes hits all of them alike."""
    from intentionvla.infer.engine import InferenceEngine
    from intentionvla.infer.policy import CheckpointPolicy

    rng = np.random.default_rng(seed)
    obs_list = [observation(rng) for _ in range(requests)]
    engines = {name: InferenceEngine.from_checkpoint(path, device="cpu") for name, path in paths.items()}
    stop_ids = {name: engine.stop_ids for name, engine in engines.items()}
    modes = {name: ("as_decoded", "full_budget") if e.max_reasoning_tokens else ("as_decoded",)
             for name, e in engines.items()}
    samples = {(name, mode): Samples() for name in engines for mode in modes[name]}
    with contextlib.ExitStack() as stack:
        clients = {}
        for name, engine in engines.items():
            server = stack.enter_context(ServerThread(CheckpointPolicy(engine), ServerConfig(port=0)))
            clients[name] = stack.enter_context(PolicyClient(server.url))
        for name, engine in engines.items():  # warm-up (allocator, caches)
            for obs in obs_list[:warmup]:
                engine.infer(obs["image"], obs["instruction"], obs["state"])
                clients[name].infer(obs)
        for obs in tqdm(obs_list, desc="requests", unit="req"):
            for (name, mode), rec in samples.items():
                engine, client = engines[name], clients[name]
                engine.stop_ids = stop_ids[name] if mode == "as_decoded" else frozenset()
                start = time.perf_counter()
                result = engine.infer(obs["image"], obs["instruction"], obs["state"])
                rec.total.append(time.perf_counter() - start)
                for k in STAGES:
                    rec.stages[k].append(float(result.timing.get(k, 0.0)))
                rec.tokens.append(len(result.reasoning_ids))
                if mode == "as_decoded" and engine.max_reasoning_tokens:
                    start = time.perf_counter()
                    engine.infer(obs["image"], obs["instruction"], obs["state"], reasoning=result.reasoning)
                    rec.reuse.append(time.perf_counter() - start)
                reply = client.infer(obs)
                rec.ws.append(client.last_roundtrip_s)
                rec.ws_overhead.append(client.last_roundtrip_s - reply["server_timing"]["infer_ms"] / 1e3)
                rec.last = result
            for name, engine in engines.items():
                engine.stop_ids = stop_ids[name]
    for rec in samples.values():
        rec.serialization = serialization_s(obs_list[0], rec.last)
    results = {}
    for name, path in paths.items():
        entry = samples[(name, "as_decoded")].summary()
        entry["full_budget"] = samples[(name, modes[name][-1])].summary()
        for summary in (entry, entry["full_budget"]):  # DDIM (DiT) or Euler (pi0) steps alike
            summary["breakdown"]["denoise_step_s"] = summary["breakdown"]["denoise_s"] / engines[name].num_inference_steps
        results[name] = {**entry, "requests": requests, "checkpoint": str(path),
                         "max_reasoning_tokens": engines[name].max_reasoning_tokens}
        print_row(name, entry)
        if len(modes[name]) > 1:
            print_row(f"{name} (full budget)", entry["full_budget"])
    return results


def print_row(name: str, entry: dict) -> None:
    b, ws = entry["breakdown"], entry["websocket"]
    print(f"{name:>24}: in-process p50 {entry['p50_s'] * 1e3:7.1f} ms p95 {entry['p95_s'] * 1e3:7.1f} ms"
          f" | websocket p50 {ws['p50_s'] * 1e3:7.1f} ms p95 {ws['p95_s'] * 1e3:7.1f} ms"
          f" | {b['reasoning_tokens']:5.1f} tok | "
          + " ".join(f"{k[:-2]} {b[k] * 1e3:.1f}" for k in (*STAGES, "denoise_step_s", "serialization_s")), flush=True)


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
    if {"ecot", "ecot-vocabulary"} <= results.keys():  # per decoded token, at the full budget
        per_token = {name: results[name]["full_budget"]["breakdown"]["decode_s"]
                     / max(results[name]["full_budget"]["breakdown"]["reasoning_tokens"], 1.0)
                     for name in ("ecot", "ecot-vocabulary")}
        r = ratios["ecot_decode_token_full_head_over_vocabulary"] = per_token["ecot"] / per_token["ecot-vocabulary"]
        print(f"ecot decode per token: full head {per_token['ecot'] * 1e3:.1f} ms, vocabulary "
              f"{per_token['ecot-vocabulary'] * 1e3:.1f} ms ({r:.2f}x)")
    return ratios


REFRESH_SETTINGS = ((1, None), (1, 8), (4, None), (4, 8), (4, 16))  # (steps_per_chunk, refresh_every)


def refresh_sweep(path: Path, task: str, episodes: int, max_steps: int) -> dict:
    """Closed-loop sim rollouts over the websocket for each refresh setting: request
    latency, server time per control step, reasoning refreshes and success rate."""
    from intentionvla.eval.remote import RemotePolicy
    from intentionvla.eval.rollout import run_episode
    from intentionvla.infer.policy import CheckpointPolicy

    rows = {}
    with ServerThread(CheckpointPolicy.from_checkpoint(path), ServerConfig(port=0)) as server, \
            RemotePolicy(server.url) as remote:
        for steps_per_chunk, refresh_every in REFRESH_SETTINGS:
            runs = [run_episode(remote, task, seed, steps_per_chunk, refresh_every, max_steps)
                    for seed in range(episodes)]
            key = f"chunk{steps_per_chunk}_refresh{refresh_every or 'each'}"
            rows[key] = {
                "steps_per_chunk": steps_per_chunk, "refresh_every": refresh_every,
                "request_p50_s": float(np.median([r["request_p50_s"] for r in runs])),
                "mean_step_s": float(np.mean([r["mean_step_s"] for r in runs])),
                "fresh_per_request": float(np.sum([r["fresh_reasonings"] for r in runs])
                                           / np.sum([r["inference_calls"] for r in runs])),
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
                        help="checkpoint dir(s); default: build tiny random-init checkpoints of every policy type")
    parser.add_argument("--json", type=Path, default=None, help="write results here")
    parser.add_argument("--requests", type=int, default=20)
    parser.add_argument("--warmup", type=int, default=2)
    parser.add_argument("--threads", type=int, default=1, help="torch threads (1 = steady on shared CPUs)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--preset", choices=("tiny", "small"), default="tiny",
                        help="backbone of the built checkpoints (without --policy)")
    parser.add_argument("--lm-layers", type=int, default=0, help="small preset: the LM's first N layers (0: all)")
    parser.add_argument("--refresh-sweep", metavar="TASK", default=None,
                        help="also run closed-loop sim rollouts of the intentionvla policy for each "
                        "reasoning-refresh setting (latency and success)")
    parser.add_argument("--episodes", type=int, default=2, help="rollouts per refresh setting")
    parser.add_argument("--max-steps", type=int, default=40, help="control steps per rollout")
    parser.add_argument("--ecot-vocabulary", type=Path, default=None, metavar="DATASET",
                        help="also ECoT decoding among the tokens of this annotated dataset's ECoT chains")
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    os.environ.setdefault("HF_HUB_OFFLINE", "1")
    with tempfile.TemporaryDirectory(prefix="latency-") as tmp:
        if args.policy:
            from intentionvla.model.checkpoint import read_config

            paths = {read_config(p)[0].policy_type: p for p in args.policy}
        else:
            print(f"building {args.preset} checkpoints ({', '.join(POLICY_TYPES)}) ...", flush=True)
            paths = build_checkpoints(Path(tmp), args.seed, args.preset, args.lm_layers, args.ecot_vocabulary)
        results = benchmark(paths, args.requests, args.warmup, args.seed)
        ratios = report_ratios(results)
        if args.refresh_sweep and "intentionvla" in paths:
            results["intentionvla"]["refresh_sweep"] = refresh_sweep(
                paths["intentionvla"], args.refresh_sweep, args.episodes, args.max_steps)
    if args.json is not None:
        from intentionvla.core.atomic import write_json

        env = {"ratios": ratios, "machine": platform.processor() or platform.machine(),
               "cpu_count": os.cpu_count(), "torch_threads": args.threads, "torch": torch.__version__}
        write_json(args.json, {name: {**entry, "env": env} for name, entry in results.items()})
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
