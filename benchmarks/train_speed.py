"""Training throughput of both stages and model FLOP utilization (MFU) on this machine.

    .venv/bin/python benchmarks/train_speed.py [--threads 2] [--steps 8] [--batch-size 8]
        [--image-size 224] [--small] [--preset tiny|small] [--lm-layers N] [--lora] [--freeze-embeddings]
        [--mixed-precision no|bf16]

Prints the measured matmul roofline (fp32 and bf16, at --threads), then samples/s and
MFU (against the fp32 roofline) of: stage 1 (full fine-tune), stage 2 on cached query
features (the default), stage 2 uncached (the frozen VLM runs every step, no grad), and
stage 2 --train-queries. Synthetic in-memory frames; the default tiny preset (~6 M params)
or --preset small (pretrained MobileNetV2 + SmolLM2-135M from their wheels).
FLOPs are the usual estimates: 6 x params x tokens for a trained forward+backward (4 x with
LoRA: no weight gradients), 2 x params x tokens for a forward only; the small preset's CNN
adds its forward per image (0.6 GFLOP at 224 px; frozen, no backward).
"""
from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests" / "train"))

from train_synthetic import TINY_OVERRIDES, compact_reasoning, make_frames, make_stage1_samples  # noqa: E402

from intentionvla.model.configuration_intentionvla import lm_layers_override  # noqa: E402
from intentionvla.train.data import Stage1Dataset, Stage2Dataset  # noqa: E402
from intentionvla.train.loop import make_accelerator, read_log  # noqa: E402
from intentionvla.train.normalization import normalizer_from_arrays  # noqa: E402
from intentionvla.train.stage1 import Stage1Config, run_stage1  # noqa: E402
from intentionvla.train.stage2 import Stage2Config, run_stage2  # noqa: E402


def matmul_tflops(dtype: torch.dtype, n: int = 1024, reps: int = 10) -> float:
    a, b = torch.randn(n, n, dtype=dtype), torch.randn(n, n, dtype=dtype)
    a @ b
    t0 = time.perf_counter()
    for _ in range(reps):
        a @ b
    return 2 * n**3 * reps / (time.perf_counter() - t0) / 1e12


def median_step_s(out: Path) -> float:
    steps = [r["step_s"] for r in read_log(out)][2:]  # skip warm-up steps
    return statistics.median(steps)


def count(module: torch.nn.Module) -> int:
    return sum(p.numel() for p in module.parameters())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--steps", type=int, default=8)
    ap.add_argument("--batch-size", type=int, default=8)
    ap.add_argument("--image-size", type=int, default=224)
    ap.add_argument("--small", action="store_true", help="the test-suite model sizes (56 px)")
    ap.add_argument("--preset", choices=("tiny", "small"), default="tiny")
    ap.add_argument("--lm-layers", type=int, default=0, help="small preset: the LM's first N layers (0: all 30)")
    ap.add_argument("--lora", action="store_true", help="stage 1 trains LoRA adapters (+ the small preset's projector)")
    ap.add_argument("--freeze-embeddings", action="store_true", help="stage 1 leaves the token embeddings frozen")
    ap.add_argument("--mixed-precision", choices=("no", "bf16"), default="no")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)

    fp32, bf16 = matmul_tflops(torch.float32), matmul_tflops(torch.bfloat16)
    print(f"matmul roofline ({args.threads} threads, 1024^3): fp32 {fp32 * 1e3:.0f} GFLOP/s, "
          f"bf16 {bf16 * 1e3:.0f} GFLOP/s")

    overrides = TINY_OVERRIDES if args.small and args.preset == "tiny" else {}
    overrides = {**overrides, **lm_layers_override(args.preset, args.lm_layers)}
    size = 56 if args.small else args.image_size
    frames = make_frames(episodes=4, length=8, size=size)
    s1_data = Stage1Dataset(make_stage1_samples(frames), frames)
    tmp = Path(tempfile.mkdtemp(prefix="train_speed_"))
    loop = dict(steps=args.steps, batch_size=args.batch_size, lr=1e-4, progress=False, log_every=1)
    accelerator = make_accelerator(args.mixed_precision)

    run_stage1(Stage1Config(out=str(tmp / "s1"), model_overrides=overrides, vocab_size=1024, preset=args.preset,
                            lora=args.lora, freeze_embeddings=args.freeze_embeddings, **loop), dataset=s1_data,
               accelerator=accelerator)
    from intentionvla.model import load_policy

    policy = load_policy(tmp / "s1").policy
    sample = s1_data[0]
    lm_tokens = policy.build_lm_batch([sample.image], [sample.prompt], [sample.target])["input_ids"].shape[1]
    cnn = getattr(policy.backbone, "vision", None)  # the small preset's frozen CNN
    vlm_params = count(policy.backbone) - (count(cnn) if cnn is not None else 0)
    cnn_flops = 0.6e9 * (size / 224) ** 2 if cnn is not None else 0.0  # one image forward
    expert_params = count(policy.action_expert)
    cfg = policy.config
    dit_tokens = cfg.num_queries + 1 + cfg.chunk_size  # condition + timestep + action tokens

    actions = np.concatenate([frames.actions(e) for e in frames.episodes()])
    s2_data = Stage2Dataset(frames, compact_reasoning(frames), cfg.chunk_size, normalizer_from_arrays(actions))
    x = s2_data[0]
    act_tokens = policy.build_action_batch([x.image], [x.instruction], [x.reasoning])["input_ids"].shape[1]
    expert_flops = 6 * expert_params * dit_tokens  # connector + DiT, fwd + bwd (upper bound)

    rows = []
    step_s = median_step_s(tmp / "s1")
    rows.append((f"stage 1 ({'LoRA' if args.lora else 'full fine-tune'})", step_s,
                 (4 if args.lora else 6) * vlm_params * lm_tokens + cnn_flops))
    t0 = time.perf_counter()
    run_stage2(Stage2Config(out=str(tmp / "cached"), init=str(tmp / "s1"), **loop), dataset=s2_data,
               accelerator=accelerator)
    cache_s = time.perf_counter() - t0 - sum(r["step_s"] for r in read_log(tmp / "cached"))
    rows.append(("stage 2 cached (default)", median_step_s(tmp / "cached"), expert_flops))
    run_stage2(Stage2Config(out=str(tmp / "queries"), init=str(tmp / "s1"), train_queries=True, **loop),
               dataset=s2_data, accelerator=accelerator)
    rows.append(("stage 2 --train-queries", median_step_s(tmp / "queries"),
                 6 * vlm_params * act_tokens + cnn_flops + expert_flops))

    # Uncached default maths: the frozen VLM forward every step (what the cache removes).
    import intentionvla.train.stage2 as s2

    original = s2.build_or_load
    s2.build_or_load = lambda *a, **k: (None, None)  # no cache: states computed per step below
    forward_only = s2.DiffusionObjective.forward

    def uncached_forward(self, batch):
        if batch.get("features") is None:
            with torch.no_grad():
                features, prompt_states = self.policy.action_states(batch["vlm"], grad=False)
            batch = {**batch, "features": features, "prompt_states": prompt_states}
        return forward_only(self, batch)

    s2.DiffusionObjective.forward = uncached_forward
    try:
        run_stage2(Stage2Config(out=str(tmp / "uncached"), init=str(tmp / "s1"), **loop), dataset=s2_data,
                   accelerator=accelerator)
    finally:
        s2.build_or_load, s2.DiffusionObjective.forward = original, forward_only
    rows.append(("stage 2 uncached (VLM fwd each step)", median_step_s(tmp / "uncached"),
                 2 * vlm_params * act_tokens + cnn_flops + expert_flops))

    print(f"model: {args.preset}, VLM {vlm_params / 1e6:.2f} M params (without a frozen CNN), "
          f"action expert {expert_params / 1e6:.2f} M; "
          f"image {size}px; stage-1 seq {lm_tokens} tokens, stage-2 seq {act_tokens} tokens; "
          f"global batch {args.batch_size}; mixed precision {args.mixed_precision}")
    print(f"{'run':40s} {'step s':>8s} {'samples/s':>10s} {'GFLOP/s':>9s} {'MFU fp32':>9s}")
    for name, sec, flops in rows:
        sps = args.batch_size / sec
        achieved = flops * sps / 1e12
        print(f"{name:40s} {sec:8.3f} {sps:10.1f} {achieved * 1e3:9.1f} {achieved / fp32:8.1%}")
    fp32_end = matmul_tflops(torch.float32)
    print(f"fp32 roofline re-measured at the end: {fp32_end * 1e3:.0f} GFLOP/s (load from other "
          f"processes shows up as a difference)")
    cached, uncached = rows[1][1], rows[3][1]
    print(f"cache speed-up: {uncached / cached:.1f}x per step (one-off caching pass {cache_s:.1f} s "
          f"for {len(s2_data)} samples)")


if __name__ == "__main__":
    main()
