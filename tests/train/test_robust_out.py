"""Robustness: training never deletes what it did not write (issue 12, item 1).

The checkpoint swap used to move any existing --out aside and delete it, so
`--out` = a folder of the user's, or `--dataset d --out d`, lost its files."""
from __future__ import annotations

import shutil

import pytest
from train_synthetic import stage1_config

from intentionvla.cli import main
from intentionvla.model.checkpoint import swap_into_place
from intentionvla.train.stage1 import run_stage1


def test_out_that_is_not_a_checkpoint_is_refused_and_kept(compact_dataset, tmp_path):
    out = tmp_path / "v"
    out.mkdir()
    (out / "p.txt").write_text("precious")
    with pytest.raises(ValueError, match=r"not a checkpoint and holds \['p.txt'\]"):
        run_stage1(stage1_config(out, steps=1), dataset=compact_dataset)
    assert (out / "p.txt").read_text() == "precious"


def test_out_inside_or_equal_to_the_dataset_is_refused(tmp_path, capsys):
    data = tmp_path / "ds"
    (data / "meta").mkdir(parents=True)
    (data / "meta" / "info.json").write_text("{}")
    for out in (data, data / "ckpt", tmp_path):
        rc = main(["train", "stage1", "--dataset", str(data), "--out", str(out), "--steps", "1"])
        err = capsys.readouterr().err
        assert rc == 2 and err.startswith("error: --out") and "overlap" in err, err
    assert (data / "meta" / "info.json").read_text() == "{}"


def test_swap_refuses_to_delete_a_foreign_folder(tmp_path):
    tmp, out = tmp_path / "tmp", tmp_path / "out"
    tmp.mkdir()
    (tmp / "config.json").write_text("{}")
    out.mkdir()
    (out / "train_log.jsonl").write_text("")  # carried: also in tmp below
    (out / "p.txt").write_text("precious")
    with pytest.raises(ValueError, match="not a checkpoint"):
        swap_into_place(tmp, out)
    assert (out / "p.txt").is_file() and tmp.is_dir()
    (out / "p.txt").unlink()
    (tmp / "train_log.jsonl").write_text("")
    swap_into_place(tmp, out)  # nothing would be lost now
    assert (out / "config.json").is_file() and not tmp.exists()


def test_existing_checkpoint_needs_resume_or_overwrite(stage1_run, compact_dataset, tmp_path):
    ckpt = tmp_path / "ck"
    shutil.copytree(stage1_run[0], ckpt)
    with pytest.raises(ValueError, match="--overwrite to start over"):
        run_stage1(stage1_config(ckpt, steps=1), dataset=compact_dataset)
    result = run_stage1(stage1_config(ckpt, steps=1, batch_size=4, overwrite=True), dataset=compact_dataset)
    assert result.step == 1


def test_a_stage2_run_refuses_a_stage1_checkpoint_as_out(stage1_run, stage2_dataset):
    from intentionvla.train.stage2 import Stage2Config, run_stage2

    init, _ = stage1_run
    with pytest.raises(ValueError, match="stage-1 checkpoint, this is stage 2"):
        run_stage2(Stage2Config(init=str(init), out=str(init), steps=1, resume=True), dataset=stage2_dataset)
