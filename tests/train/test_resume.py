"""An interrupted run resumed from its checkpoint ends with the same weights as an
uninterrupted one (model, optimizer, scheduler, RNG and data position restored)."""
from __future__ import annotations

import json

import pytest
import torch
from train_synthetic import stage1_config
from safetensors.torch import load_file

from intentionvla.train.checkpointing import TRAIN_STATE_DIR
from intentionvla.train.loop import read_log
from intentionvla.train.stage1 import run_stage1
from intentionvla.train.stage2 import Stage2Config, run_stage2


def _all_weights(ckpt):
    out = load_file(str(ckpt / "model.safetensors"))
    out.update({f"backbone.{k}": v for k, v in load_file(str(ckpt / "backbone" / "model.safetensors")).items()})
    return out


def _assert_same(a, b):
    wa, wb = _all_weights(a), _all_weights(b)
    assert wa.keys() == wb.keys()
    for name in wa:
        assert torch.equal(wa[name], wb[name]), name


@pytest.mark.parametrize("lora", [False, True])
def test_stage1_resume_equals_uninterrupted(compact_dataset, tmp_path, lora):
    kw = dict(steps=6, batch_size=4, save_every=3, log_every=1, lora=lora, lora_rank=4)
    run_stage1(stage1_config(tmp_path / "full", **kw), dataset=compact_dataset)
    run_stage1(stage1_config(tmp_path / "cut", stop_after=3, **kw), dataset=compact_dataset)
    state = json.loads((tmp_path / "cut" / TRAIN_STATE_DIR / "trainer.json").read_text())
    assert state["step"] == 3 and state["data_position"] == 12  # crosses the 8-sample epoch
    run_stage1(stage1_config(tmp_path / "cut", resume=True, **kw), dataset=compact_dataset)
    _assert_same(tmp_path / "full", tmp_path / "cut")
    assert [r["loss"] for r in read_log(tmp_path / "full")] == [r["loss"] for r in read_log(tmp_path / "cut")]


def test_stage2_resume_equals_uninterrupted(stage1_run, stage2_dataset, tmp_path):
    init, _ = stage1_run
    kw = dict(init=str(init), steps=6, batch_size=4, save_every=2, lr=1e-3, progress=False, n_noise_samples=2)
    run_stage2(Stage2Config(out=str(tmp_path / "full"), **kw), dataset=stage2_dataset)
    run_stage2(Stage2Config(out=str(tmp_path / "cut"), stop_after=4, **kw), dataset=stage2_dataset)
    run_stage2(Stage2Config(out=str(tmp_path / "cut"), resume=True, **kw), dataset=stage2_dataset)
    _assert_same(tmp_path / "full", tmp_path / "cut")


def test_existing_checkpoint_needs_resume_flag(stage1_run, compact_dataset):
    out, _ = stage1_run
    with pytest.raises(ValueError, match="--resume"):
        run_stage1(stage1_config(out), dataset=compact_dataset)


def test_resume_with_changed_settings_is_refused(compact_dataset, tmp_path):
    run_stage1(stage1_config(tmp_path / "c", steps=2, batch_size=4), dataset=compact_dataset)
    with pytest.raises(ValueError, match="batch_size"):
        run_stage1(stage1_config(tmp_path / "c", steps=4, batch_size=8, resume=True), dataset=compact_dataset)
