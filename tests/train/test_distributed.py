"""Two CPU processes (torchrun, gloo DDP) train to the same weights as one process with
the same global batch."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import torch
from ddp_worker import run
from safetensors.torch import load_file

from intentionvla.train.loop import read_log

HERE = Path(__file__).parent


def _weights(ckpt: Path) -> dict[str, torch.Tensor]:
    return load_file(str(ckpt / "backbone" / "model.safetensors"))


def test_two_gloo_processes_match_one(tmp_path):
    single = tmp_path / "single"
    run(str(single))
    double = tmp_path / "ddp"
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": str(HERE.parents[1] / "src")}
    cmd = [sys.executable, "-m", "torch.distributed.run", "--nproc_per_node", "2", "--master_port", "29533",
           str(HERE / "ddp_worker.py"), str(double)]
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]

    a, b = _weights(single), _weights(double)
    assert a.keys() == b.keys()
    for name in a:
        torch.testing.assert_close(a[name], b[name], rtol=1e-4, atol=1e-5, msg=name)
    la, lb = read_log(single), read_log(double)
    assert [r["step"] for r in la] == [r["step"] for r in lb] == [1, 2, 3, 4]
    assert {r["processes"] for r in la} == {1} and {r["processes"] for r in lb} == {2}
    for ra, rb in zip(la, lb):
        assert abs(ra["loss"] - rb["loss"]) < 1e-4 * max(1.0, ra["loss"])


def test_grad_accumulation_matches_one_big_batch(tmp_path):
    run(str(tmp_path / "a"), grad_accum=1)
    run(str(tmp_path / "b"), grad_accum=2)
    a, b = _weights(tmp_path / "a"), _weights(tmp_path / "b")
    for name in a:
        torch.testing.assert_close(a[name], b[name], rtol=1e-4, atol=1e-5, msg=name)
