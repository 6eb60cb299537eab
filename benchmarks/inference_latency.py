"""Inference latency of the engine: p50 / p95 per stage, for each policy type.

By default it builds RANDOM-WEIGHT tiny policies (same backbone size and tokenizer for
all; the tokenizer is trained on the compact phrases of the simulator's objects plus a
few instructions, as a trained checkpoint's would be) and times:

    intentionvla        compact reasoning decoded under its grammar (the default:
                        jump-forward over forced tokens, see infer/constrained.py)
    intentionvla-free   the same policy with free greedy decoding of its full 32-token
                        budget (the engine before grammar decoding; `--no-free` drops it)
    ecot                free greedy chain of thought, full 256-token budget
    action-only         no reasoning

Untrained weights never stop on their own, so free decoding ignores the end token and
decodes its whole budget (the cost the paper compares); under the grammar a random model
picks some phrase, and varying the image per iteration varies the phrase (decode steps
are reported, with the grammar's worst case). Pass `--policy CKPT` to time a trained
checkpoint instead (reasoning stops where it ends).

Quiet-machine note: other jobs may share this machine. Timings use 1 torch thread (the
steadiest under load), interleave the policy types (iteration i runs every policy once,
so a load spike hits all of them alike) and report the median (p50) over `--iters`.

    .venv/bin/python benchmarks/inference_latency.py [--iters 30] [--threads 1] [--policy CKPT] [--json]
"""
from __future__ import annotations

import argparse
import json
import platform
import sys
import tempfile

import numpy as np
import torch

from intentionvla.infer import TIMING_KEYS, InferenceEngine
from intentionvla.core.grammar import compact_phrases
from intentionvla.model import POLICY_TYPES, save_tiny_checkpoint
from intentionvla.sim.objects import catalog_names

INSTRUCTIONS = ["I am thirsty, could you help me?", "I need to call my mom", "put the phone on the charger",
                "hand me something to write with", "the user wants the cup, so grasp it and hand it over"]
TARGETS = {"intentionvla": 1.5, "ecot": 10.0}  # issue targets, tiny preset on CPU


def build_engines(tmp: str, policy: str | None, types: list[str], free_row: bool,
                  **load: object) -> dict[str, InferenceEngine]:
    """name -> engine; random tiny checkpoints unless `policy` is given. `load`: device,
    dtype, num_inference_steps (the same for every policy)."""
    objects = catalog_names()
    if policy:
        engine = InferenceEngine.from_checkpoint(policy, **load)
        return {engine.config.policy_type: engine}
    texts = compact_phrases(objects) + INSTRUCTIONS
    engines = {}
    for t in types:
        path = save_tiny_checkpoint(f"{tmp}/{t}", t, texts=texts)
        engines[t] = InferenceEngine.from_checkpoint(path, reasoning_objects=objects, **load)
        if t == "intentionvla" and free_row:
            engines["intentionvla-free"] = InferenceEngine.from_checkpoint(
                path, reasoning_objects=objects, constrained=False, **load)
    for engine in engines.values():
        if not engine.constrained:
            engine.stop_ids = frozenset()  # random weights: free decoding spends its whole budget
    return engines


def measure(engines: dict[str, InferenceEngine], iters: int, warmup: int) -> dict[str, dict]:
    rng = np.random.default_rng(0)
    images = [rng.integers(0, 256, (224, 224, 3), dtype=np.uint8) for _ in range(iters)]
    state = np.zeros(7, np.float32)
    for engine in engines.values():
        engine.warmup(warmup)
    runs: dict[str, list] = {name: [] for name in engines}
    for i, image in enumerate(images):  # interleaved: every policy once per iteration
        for name, engine in engines.items():
            runs[name].append(engine.infer(image, INSTRUCTIONS[0], state, seed=i))
    out = {}
    for name, results in runs.items():
        engine = engines[name]
        row = {"reasoning_tokens": float(np.median([len(r.reasoning_ids) for r in results])),
               "decode_steps": float(np.median([r.decode_steps for r in results])),
               "decode_steps_max": int(max(r.decode_steps for r in results)),
               "constrained": engine.constrained,
               "grammar_max_decode_steps": engine.constraint.max_decode_steps if engine.constrained else None}
        for key in TIMING_KEYS:
            ms = np.array([r.timing[key] for r in results]) * 1e3
            row[key] = {"p50_ms": float(np.percentile(ms, 50)), "p95_ms": float(np.percentile(ms, 95))}
        out[name] = row
    return out


def ratios(results: dict[str, dict]) -> dict[str, float]:
    p50 = {name: r["total_s"]["p50_ms"] for name, r in results.items()}
    out = {}
    if "intentionvla" in p50 and "action-only" in p50:
        out["intentionvla / action-only"] = p50["intentionvla"] / p50["action-only"]
    if "ecot" in p50 and "intentionvla" in p50:
        out["ecot / intentionvla"] = p50["ecot"] / p50["intentionvla"]
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--policy", default=None, help="checkpoint dir (default: random tiny policies)")
    parser.add_argument("--policy-types", nargs="+", default=list(POLICY_TYPES), choices=list(POLICY_TYPES))
    parser.add_argument("--no-free", action="store_true", help="skip the free-decoding intentionvla row")
    parser.add_argument("--iters", type=int, default=30)
    parser.add_argument("--warmup", type=int, default=3)
    parser.add_argument("--threads", type=int, default=1, help="torch threads (1 = steady on a shared machine)")
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--dtype", default=None, choices=["float32", "bfloat16", "float16"])
    parser.add_argument("--num-inference-steps", type=int, default=None,
                        help="DDIM steps for every policy (default: the checkpoint's, 10)")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)

    with tempfile.TemporaryDirectory() as tmp:
        engines = build_engines(tmp, args.policy, args.policy_types, not args.no_free, device=args.device,
                                dtype=args.dtype, num_inference_steps=args.num_inference_steps)
        results = measure(engines, args.iters, args.warmup)

    header = {"device": args.device, "threads": args.threads, "torch": torch.__version__,
              "cpu": platform.processor() or platform.machine(), "iters": args.iters,
              "ddim_steps": next(iter(engines.values())).num_inference_steps,
              "weights": args.policy or "random tiny (untrained)"}
    if args.json:
        print(json.dumps({"setup": header, "results": results, "ratios": ratios(results)}, indent=2))
        return 0
    print("inference latency, " + ", ".join(f"{k}={v}" for k, v in header.items()))
    print("(shared machine: policies interleaved, 1 thread, p50 is the number to compare)")
    print(f"{'policy':<18}{'tokens':>7}{'steps':>6}" + "".join(f"{k.removesuffix('_s'):>22}" for k in TIMING_KEYS))
    print(f"{'':<31}" + "".join(f"{'p50 / p95 ms':>22}" for _ in TIMING_KEYS))
    for name, r in results.items():
        cells = "".join(f"{r[k]['p50_ms']:>13.1f} / {r[k]['p95_ms']:<6.1f}" for k in TIMING_KEYS)
        print(f"{name:<18}{r['reasoning_tokens']:>7.0f}{r['decode_steps']:>6.0f}{cells}")
    for name, r in results.items():
        if r["constrained"]:
            print(f"{name}: grammar decoding, {r['decode_steps_max']} decode steps at most here "
                  f"({r['grammar_max_decode_steps']} for the grammar's worst phrase)")
    for label, value in ratios(results).items():
        target = TARGETS["intentionvla" if label.startswith("intentionvla") else "ecot"]
        verdict = "meets" if (value <= target if label.startswith("intentionvla") else value >= target) else "misses"
        print(f"{label}: {value:.2f}x ({verdict} the target {'<=' if label.startswith('intentionvla') else '>='}"
              f" {target}x)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
