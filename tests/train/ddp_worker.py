"""Stage 1 on the synthetic data; run directly or under torchrun (tests/train/test_distributed.py).

    python -m torch.distributed.run --nproc_per_node 2 tests/train/ddp_worker.py OUT
"""
from __future__ import annotations

import sys
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).parent))

from train_synthetic import TINY_OVERRIDES, make_frames, make_stage1_samples  # noqa: E402

from intentionvla.train.data import Stage1Dataset  # noqa: E402
from intentionvla.train.stage1 import Stage1Config, run_stage1  # noqa: E402

STEPS, BATCH = 4, 8


def run(out: str, grad_accum: int = 1):
    torch.set_num_threads(1)
    frames = make_frames(episodes=2, length=4)
    dataset = Stage1Dataset(make_stage1_samples(frames), frames)  # all three formats
    cfg = Stage1Config(out=out, steps=STEPS, batch_size=BATCH, grad_accum=grad_accum, lr=3e-3,
                       model_overrides=TINY_OVERRIDES, vocab_size=300, progress=False, log_every=1)
    return run_stage1(cfg, dataset=dataset)


if __name__ == "__main__":
    run(sys.argv[1], int(sys.argv[2]) if len(sys.argv) > 2 else 1)
