"""Inference latency of the engine: p50 / p95 per stage, for each policy type.

By default it builds RANDOM-WEIGHT tiny policies (intentionvla, ecot, action-only) and,
since untrained weights stop at random, ignores the end token so that each decodes its
full reasoning budget (compact: 32 tokens, ECoT chain: 256): the cost the paper compares.
Pass `--policy CKPT` to time a trained checkpoint instead (reasoning stops where it ends).

    .venv/bin/python benchmarks/inference_latency.py [--iters 20] [--threads 1] [--policy CKPT]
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
from intentionvla.model import POLICY_TYPES, save_tiny_checkpoint


def measure(engine: InferenceEngine, iters: int, warmup: int) -> dict:
    image = np.random.default_rng(0).integers(0, 256, (224, 224, 3), dtype=np.uint8)
    state = np.zeros(7, np.float32)
    engine.warmup(warmup)
    runs = [engine.infer(image, "I am thirsty, could you help me?", state, seed=i) for i in range(iters)]
    out = {"reasoning_tokens": float(np.median([len(r.reasoning_ids) for r in runs]))}
    for key in TIMING_KEYS:
        ms = np.array([r.timing[key] for r in runs]) * 1e3
        out[key] = {"p50_ms": float(np.percentile(ms, 50)), "p95_ms": float(np.percentile(ms, 95))}
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--policy", default=None, help="checkpoint dir (default: random tiny policies)")
    parser.add_argument("--policy-types", nargs="+", default=list(POLICY_TYPES), choices=POLICY_TYPES)
    parser.add_argument("--iters", type=int, default=20)
    parser.add_argument("--warmup", type=int, default=3)
    parser.add_argument("--threads", type=int, default=1, help="torch threads (1 = steady on a shared machine)")
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--dtype", default=None, choices=["float32", "bfloat16", "float16"])
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)

    results = {}
    with tempfile.TemporaryDirectory() as tmp:
        if args.policy:
            targets = {"checkpoint": args.policy}
        else:
            targets = {t: save_tiny_checkpoint(f"{tmp}/{t}", t) for t in args.policy_types}
        for name, path in targets.items():
            engine = InferenceEngine.from_checkpoint(path, device=args.device, dtype=args.dtype)
            if not args.policy:
                engine.stop_ids = frozenset()  # random weights: always decode the whole budget
            results[engine.config.policy_type if name == "checkpoint" else name] = measure(
                engine, args.iters, args.warmup)

    header = {"device": args.device, "threads": args.threads, "torch": torch.__version__,
              "cpu": platform.processor() or platform.machine(), "iters": args.iters,
              "weights": args.policy or "random tiny (untrained)"}
    if args.json:
        print(json.dumps({"setup": header, "results": results}, indent=2))
        return 0
    print("inference latency, " + ", ".join(f"{k}={v}" for k, v in header.items()))
    print(f"{'policy_type':<13}{'tokens':>7}" + "".join(f"{k.removesuffix('_s'):>22}" for k in TIMING_KEYS))
    print(f"{'':<20}" + "".join(f"{'p50 / p95 ms':>22}" for _ in TIMING_KEYS))
    for name, r in results.items():
        cells = "".join(f"{r[k]['p50_ms']:>13.1f} / {r[k]['p95_ms']:<6.1f}" for k in TIMING_KEYS)
        print(f"{name:<13}{r['reasoning_tokens']:>7.0f}{cells}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
