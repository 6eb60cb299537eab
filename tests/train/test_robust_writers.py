"""Issue 45, items 2 and 3: `--overwrite` replaces only a checkpoint that this project's
marker names of the same kind and never deletes files training did not write; one writer
per --out; a resume on a changed dataset is refused (unless --allow-dataset-change)."""
from __future__ import annotations

import json
import shutil
import subprocess
import sys
import time

import pytest
from train_synthetic import stage1_config

from intentionvla.cli import main
from intentionvla.core.locks import lock_path
from intentionvla.model.checkpoint import MARKER_FILE, read_marker, swap_into_place
from intentionvla.train.loop import _check_same_run, with_dataset
from intentionvla.train.stage1 import run_stage1


def test_every_checkpoint_is_marked_with_its_kind_and_files(stage1_run):
    marker = read_marker(stage1_run[0])
    assert marker["kind"] == "stage1" and "config.json" in marker["files"] and MARKER_FILE in marker["files"]
    assert "train_state/trainer.json" in marker["files"]


def test_overwrite_refuses_a_hugging_face_model_folder(compact_dataset, tmp_path):
    hf = tmp_path / "Qwen2.5-VL"
    (hf / "src").mkdir(parents=True)
    (hf / "config.json").write_text(json.dumps({"model_type": "qwen2_5_vl"}))
    (hf / "NOTES.md").write_text("my notes")
    (hf / "src" / "patch.py").write_text("print('mine')")
    with pytest.raises(ValueError, match="--overwrite replaces only a checkpoint this project marked"):
        run_stage1(stage1_config(hf, steps=1, batch_size=4, overwrite=True), dataset=compact_dataset)
    assert (hf / "NOTES.md").read_text() == "my notes" and (hf / "src" / "patch.py").is_file()


def test_overwrite_never_deletes_the_users_files_in_a_checkpoint(stage1_run, compact_dataset, tmp_path, capsys):
    ckpt = shutil.copytree(stage1_run[0], tmp_path / "ck")
    (ckpt / "eval_results.json").write_text("{}")
    (ckpt / "videos").mkdir()
    (ckpt / "videos" / "trial-0.mp4").write_bytes(b"\0")
    with pytest.raises(ValueError, match=r"would delete files that training did not write: \['eval_results.json', "
                                         r"'videos/trial-0.mp4'\]"):
        run_stage1(stage1_config(ckpt, steps=1, batch_size=4, overwrite=True), dataset=compact_dataset)
    assert (ckpt / "eval_results.json").is_file() and (ckpt / "videos" / "trial-0.mp4").is_file()


def test_overwrite_refuses_a_checkpoint_of_another_kind(stage1_run, compact_dataset, tmp_path):
    ckpt = shutil.copytree(stage1_run[0], tmp_path / "ck")
    marker = json.loads((ckpt / MARKER_FILE).read_text())
    (ckpt / MARKER_FILE).write_text(json.dumps({**marker, "kind": "stage2"}))
    with pytest.raises(ValueError, match="holds a stage2 checkpoint, this run writes a stage1 one"):
        run_stage1(stage1_config(ckpt, steps=1, batch_size=4, overwrite=True), dataset=compact_dataset)


def test_the_swap_itself_keeps_unlisted_files(stage1_run, tmp_path):
    out = shutil.copytree(stage1_run[0], tmp_path / "out")
    (out / "eval_results.json").write_text("{}")
    tmp = shutil.copytree(stage1_run[0], tmp_path / "tmp")
    with pytest.raises(ValueError, match=r"holds files this project did not write: \['eval_results.json'\]"):
        swap_into_place(tmp, out)
    assert (out / "eval_results.json").is_file() and tmp.is_dir()


def _hold_lock(out) -> subprocess.Popen:
    code = ("import sys, time; from intentionvla.core.locks import exclusive_writer\n"
            f"with exclusive_writer({str(out)!r}):\n    print('held', flush=True); time.sleep(60)")
    holder = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    assert holder.stdout.readline().strip() == "held"
    return holder


def test_a_second_writer_on_the_same_out_is_refused_at_once(tmp_path, capsys):
    out = tmp_path / "ck"
    holder = _hold_lock(out)  # a real other process, as a second `train stage1` would be
    try:
        start = time.perf_counter()
        rc = main(["train", "stage1", "--dataset", str(tmp_path / "ds"), "--out", str(out), "--steps", "1"])
        err = capsys.readouterr().err
        assert rc == 2 and time.perf_counter() - start < 5
        assert err.strip() == (f"error: --out {out} is being written by another run (pid {holder.pid}): wait for it "
                               f"to finish, or choose another --out"), err
    finally:
        holder.kill()
        holder.wait()
    assert lock_path(out).is_file() and not out.exists()  # the lock lives beside the checkpoint


def test_the_lock_is_released_when_its_holder_dies(compact_dataset, tmp_path):
    out = tmp_path / "ck"
    holder = _hold_lock(out)
    holder.kill()  # SIGKILL: the kernel drops the flock
    holder.wait()
    assert run_stage1(stage1_config(out, steps=1, batch_size=4), dataset=compact_dataset).step == 1


def _tiny_dataset(root) -> None:
    import numpy as np

    from intentionvla.data.lerobot_v3 import LeRobotV3Writer

    frames = {"observation.state": np.zeros((3, 7), np.float32), "observation.joints": np.zeros((3, 8), np.float32),
              "action": np.zeros((3, 7), np.float32), "observation.gt_boxes": np.full((3, 6, 4), np.nan, np.float32)}
    meta = {"task_id": "t", "instruction": "hi", "instruction_kind": "direct", "target_object": "phone",
            "placement_object": "hand", "object_names": ["phone"], "calibration": {}, "seed": 0}
    with LeRobotV3Writer(root, fps=10, cameras=(), image_shape=(8, 8)) as writer:
        writer.add_episode(frames, {}, meta)
        writer.finalize()


def test_a_resume_on_a_changed_dataset_is_refused(tmp_path):
    root = tmp_path / "ds"
    _tiny_dataset(root)
    saved = with_dataset({"stage": 1}, root)
    assert saved["dataset"] == str(root.resolve()) and len(saved["dataset_fingerprint"]) == 64
    moved = shutil.copytree(root, tmp_path / "moved")
    _check_same_run(saved, with_dataset({"stage": 1}, moved))  # the same content elsewhere: fine
    info = json.loads((moved / "meta/info.json").read_text())
    (moved / "meta/info.json").write_text(json.dumps({**info, "robot_type": "other"}))
    with pytest.raises(ValueError, match=r"cannot resume: the dataset changed since the run started .*"
                                         r"--allow-dataset-change"):
        _check_same_run(saved, with_dataset({"stage": 1}, moved))
    _check_same_run(saved, with_dataset({"stage": 1}, moved), allow_dataset_change=True)
