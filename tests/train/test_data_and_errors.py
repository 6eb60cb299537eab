"""Sample order, action chunks, format mixing, and clear errors on bad input."""
from __future__ import annotations

import json

import numpy as np
import pytest
from train_synthetic import stage1_config
from train_synthetic import make_stage1_samples

from intentionvla.cli import main
from intentionvla.train.checkpointing import TRAIN_STATE_DIR, load_train_state
from intentionvla.train.data import SampleOrder, Stage1Dataset, Stage2Dataset, parse_format_weights, rank_slice
from intentionvla.train.stage1 import run_stage1
from intentionvla.train.stage2 import Stage2Config, run_stage2


def test_sample_order_is_deterministic_and_world_size_independent():
    order = SampleOrder(10, seed=3)
    stream = order.global_batch(0, 35)
    assert sorted(stream[:10]) == list(range(10)) and sorted(stream[10:20]) == list(range(10))
    assert np.array_equal(SampleOrder(10, seed=3).global_batch(7, 12), stream[7:19])  # resumable
    assert not np.array_equal(SampleOrder(10, seed=4).global_batch(0, 10), stream[:10])
    batch = order.global_batch(4, 8)
    assert np.array_equal(np.concatenate([rank_slice(batch, r, 2) for r in range(2)]), batch)
    with pytest.raises(ValueError, match="divisible"):
        rank_slice(batch, 0, 3)


def test_format_weights_set_the_mix(frames):
    samples = make_stage1_samples(frames)
    ds = Stage1Dataset(samples, frames, parse_format_weights("intention=0,spatial=1,compact=3"))
    drawn = SampleOrder(len(ds), 0, ds.sample_weights()).global_batch(0, 4000)
    kinds = np.array([samples[i].kind for i in drawn])
    assert (kinds == "intention").sum() == 0
    assert 2.5 < (kinds == "compact").sum() / (kinds == "spatial").sum() < 3.5
    with pytest.raises(ValueError, match="unknown stage-1 format"):
        parse_format_weights("intent=1")
    with pytest.raises(ValueError, match="number"):
        parse_format_weights("compact=lots")


def test_format_batches_hold_one_format_each_at_its_share_and_resume(frames):
    samples = make_stage1_samples(frames)
    ds = Stage1Dataset(samples, frames, parse_format_weights("intention=0.5,spatial=1,compact=2"))
    order = ds.format_batches(batch_size=4, seed=0)
    batches = [order.global_batch(4 * s, 4) for s in range(700)]
    kinds = [{samples[i].kind for i in b} for b in batches]
    assert all(len(k) == 1 for k in kinds)  # one format per batch
    counts = {k: sum(kind == {k} for kind in kinds) for k in ("intention", "spatial", "compact")}
    assert 1.6 < counts["compact"] / counts["spatial"] < 2.4 and 0.35 < counts["intention"] / counts["spatial"] < 0.7
    compact = np.concatenate([b for b, k in zip(batches, kinds) if k == {"compact"}])
    n = sum(s.kind == "compact" for s in samples)
    assert sorted(compact[:n]) == sorted(i for i, s in enumerate(samples) if s.kind == "compact")  # an epoch each
    fresh = ds.format_batches(batch_size=4, seed=0)  # a resumed run draws the same batch at the same position
    assert np.array_equal(fresh.global_batch(4 * 650, 4), batches[650])
    assert not np.array_equal(ds.format_batches(4, 1).global_batch(0, 4), batches[0])  # another seed, another stream
    with pytest.raises(ValueError, match="whole batches"):
        order.global_batch(2, 4)
    with pytest.raises(ValueError, match="share 0"):
        Stage1Dataset(samples, frames, parse_format_weights("intention=0,spatial=0,compact=0")).format_batches(4, 0)


def test_a_frame_stride_keeps_every_kth_frame_of_each_episode(frames, stage2_dataset):
    strided = Stage2Dataset(frames, stage2_dataset.reasoning, stage2_dataset.horizon, stage2_dataset.normalizer,
                            frame_stride=3)
    assert strided.keys == [(e, i) for e in frames.episodes() for i in range(0, frames.num_frames(e), 3)]
    assert 0 < len(strided) < len(stage2_dataset)
    k = strided.keys.index((0, 3))  # the same frame gives the same chunk with or without the stride
    assert np.array_equal(strided.chunk(k), stage2_dataset.chunk(stage2_dataset.keys.index((0, 3))))
    with pytest.raises(ValueError, match="frame_stride"):
        Stage2Dataset(frames, stage2_dataset.reasoning, stage2_dataset.horizon, stage2_dataset.normalizer,
                      frame_stride=0)


def test_bad_configs_raise_clear_errors(compact_dataset, tmp_path):
    with pytest.raises(ValueError, match="--steps"):
        run_stage1(stage1_config(tmp_path / "a", steps=0), dataset=compact_dataset)
    with pytest.raises(ValueError, match="divisible"):
        run_stage1(stage1_config(tmp_path / "b", batch_size=6, grad_accum=4), dataset=compact_dataset)
    with pytest.raises(ValueError, match="model-path"):
        run_stage1(stage1_config(tmp_path / "c", preset="qwen2.5-vl"), dataset=compact_dataset)
    with pytest.raises(ValueError, match="override"):
        run_stage1(stage1_config(tmp_path / "d", model_overrides={"num_querys": 3}), dataset=compact_dataset)
    with pytest.raises(ValueError, match="no stage-1 samples"):
        Stage1Dataset([], compact_dataset.frames)


def test_bad_checkpoints_raise_clear_errors(stage1_run, stage2_dataset, tmp_path):
    with pytest.raises(FileNotFoundError, match="not found"):
        run_stage2(Stage2Config(init=str(tmp_path / "missing"), out=str(tmp_path / "o")), dataset=stage2_dataset)
    # A corrupt train state.
    init, _ = stage1_run
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / TRAIN_STATE_DIR).mkdir()
    (bad / TRAIN_STATE_DIR / "trainer.json").write_text("{not json")
    (bad / TRAIN_STATE_DIR / "tensors.safetensors").write_bytes(b"garbage")
    with pytest.raises(ValueError, match="not valid JSON"):
        load_train_state(bad, [])
    (bad / TRAIN_STATE_DIR / "trainer.json").write_text(json.dumps({"format_version": 1}))
    with pytest.raises(ValueError, match="safetensors"):
        load_train_state(bad, [])
    with pytest.raises(FileNotFoundError, match="cannot resume"):
        load_train_state(tmp_path, [])


def test_cli_reports_bad_input_in_one_line(tmp_path, capsys):
    rc = main(["train", "stage1", "--dataset", str(tmp_path / "nope"), "--out", str(tmp_path / "o"), "--steps", "1"])
    assert rc == 2
    assert "error:" in capsys.readouterr().err
