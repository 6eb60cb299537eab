"""The `intentionvla train` CLI on a real recorded + annotated simulator dataset."""
from __future__ import annotations

import json
import shlex

import numpy as np
import pytest
from train_synthetic import TINY_OVERRIDES

from intentionvla.core.grammar import compact_object
from intentionvla.cli import main
from intentionvla.train.feature_cache import CACHE_DIR
from intentionvla.train.loop import read_log
from intentionvla.train.stage1 import model_override_flags


@pytest.fixture(scope="module")
def annotated(tmp_path_factory):
    record = pytest.importorskip("intentionvla.sim.record", reason="simulator recorder not available")
    pipeline = pytest.importorskip("intentionvla.annotate.pipeline", reason="annotator not available")
    root = tmp_path_factory.mktemp("real") / "ds"
    record.record_dataset("train", 2, root, seed=0, workers=1, tasks=["phone_on_hand"], image_size=96)
    pipeline.AnnotationPipeline(root, pipeline.open_dataset(root), workers=1, progress=False).run()
    return root


def test_cli_trains_both_stages_on_a_recorded_dataset(annotated, tmp_path, capsys):
    from intentionvla.infer.engine import InferenceEngine
    from intentionvla.train.data import LeRobotFrames

    s1, s2 = tmp_path / "s1", tmp_path / "s2"
    common = ["--dataset", str(annotated), "--batch-size", "4", "--no-progress", "--log-every", "1"]
    assert main(["train", "stage1", *common, "--out", str(s1), "--steps", "3", "--vocab-size", "400",
                 *model_override_flags(TINY_OVERRIDES), "--drop", "spatial"]) == 0
    assert main(["train", "stage2", *common, "--init", str(s1), "--out", str(s2), "--steps", "3"]) == 0
    assert main(["train", "stage2", *common, "--init", str(s1), "--out", str(s2), "--steps", "5",
                 "--resume"]) == 0
    assert [r["step"] for r in read_log(s2)] == [1, 2, 3, 4, 5]
    # The checkpoint keeps the resolved config and the command derived from it: the command
    # parses back to that config, and `train resume` continues the run from it alone.
    from intentionvla.core.run_config import from_dict, parse
    from intentionvla.train.stage2 import Stage2Config

    extra = json.loads((s2 / "config.json").read_text())["extra"]
    saved = from_dict(Stage2Config, extra["train"])
    assert (saved.steps, saved.batch_size, saved.init, saved.resume) == (5, 4, str(s1), True)
    assert parse(Stage2Config, shlex.split(extra["command"])[3:], "intentionvla train stage2") == saved
    assert main(["train", "resume", "--out", str(s2), "--steps", "6", "--no-progress"]) == 0
    assert [r["step"] for r in read_log(s2)] == [1, 2, 3, 4, 5, 6]
    assert "resuming: intentionvla train stage2" in capsys.readouterr().out
    assert main(["train", "resume", "--out", str(tmp_path / "none")]) == 2
    assert "holds no saved checkpoint" in capsys.readouterr().err
    # Resuming a finished run is a no-op that reads no data (an empty --dataset proves it),
    # and still refuses changed settings.
    finished = ["--init", str(s1), "--out", str(s2), "--steps", "6", "--resume", "--no-progress"]
    assert main(["train", "stage2", "--dataset", str(tmp_path / "nowhere"), "--batch-size", "4", *finished]) == 0
    assert "already trained to step 6" in capsys.readouterr().out
    assert [r["step"] for r in read_log(s2)] == [1, 2, 3, 4, 5, 6]
    assert main(["train", "stage2", "--dataset", str(annotated), "--batch-size", "2", *finished]) != 0
    assert "batch_size: 4 -> 2" in capsys.readouterr().err
    assert (s2 / CACHE_DIR / "cache.json").is_file()
    norm = json.loads((s2 / "normalization.json").read_text())
    assert "action" in json.dumps(norm)

    # The grammar's vocabulary travels from stage 1 through stage 2, so the engine decodes
    # under it by default: the objects the compact reasoning names, and those the simulator
    # recording declares an instruction may name (novel objects, the moving hand).
    s1_objects = json.loads((s1 / "config.json").read_text())["extra"]["reasoning_objects"]
    assert {"phone", "hand", "plate", "moving hand"} <= set(s1_objects)
    assert s1_objects == json.loads((s2 / "config.json").read_text())["extra"]["reasoning_objects"]
    assert json.loads((s2 / "config.json").read_text())["policy"]["camera"] == "front"
    frames = LeRobotFrames(annotated)
    engine = InferenceEngine.from_checkpoint(s2)
    assert engine.constrained
    result = engine.infer(frames.image(0, 0), frames.instruction(0))
    assert result.actions.shape == (TINY_OVERRIDES["chunk_size"], 7) and np.isfinite(result.actions).all()
    assert compact_object(result.reasoning) in s1_objects

    # The image-reliance probe scores every format with true, shuffled and blank frames.
    probe = tmp_path / "probe.json"
    assert main(["train", "probe-image", "--policy", str(s1), "--dataset", str(annotated),
                 "--samples", "12", "--json", str(probe), "--no-progress"]) == 0
    formats = json.loads(probe.read_text())["formats"]
    assert set(formats) == {"intention", "spatial", "compact"}  # all formats, even one stage 1 dropped
    for row in formats.values():
        assert all(np.isfinite(row[v]) and row[v] > 0 for v in ("true", "shuffled", "blank"))
        assert row["blank"] != row["true"]  # the image reaches the loss
    assert sum(row["samples"] for row in formats.values()) == 12


def test_frame_cache_evicts_by_size_and_returns_the_same_frames(annotated):
    from intentionvla.train.data import LeRobotFrames

    roomy, tight = LeRobotFrames(annotated), LeRobotFrames(annotated, cache_bytes=1)
    for episode, frame in [(0, 0), (1, 3), (0, 5), (1, 0)]:
        np.testing.assert_array_equal(tight.image(episode, frame), roomy.image(episode, frame))
        assert list(tight._videos) == [episode]  # over budget: only the last episode is kept
    assert len(roomy._videos) == 2


def test_train_resume_refuses_a_changed_dataset(annotated, tmp_path, capsys):
    """Issue 45, item 3: stage 1's run config kept neither the dataset nor a fingerprint."""
    import shutil

    data, out = shutil.copytree(annotated, tmp_path / "ds"), tmp_path / "s1"
    assert main(["train", "stage1", "--dataset", str(data), "--out", str(out), "--steps", "2", "--batch-size", "4",
                 "--save-every", "1", "--stop-after", "1", "--log-every", "1", "--no-progress", "--vocab-size", "400",
                 *model_override_flags(TINY_OVERRIDES)]) == 0
    saved = json.loads((out / "train_state" / "trainer.json").read_text())["run_config"]
    assert saved["dataset"] == str(data.resolve()) and len(saved["dataset_fingerprint"]) == 64
    info = json.loads((data / "meta" / "info.json").read_text())
    (data / "meta" / "info.json").write_text(json.dumps({**info, "robot_type": "another robot"}))
    capsys.readouterr()
    assert main(["train", "resume", "--out", str(out), "--no-progress"]) == 2
    assert "error: cannot resume: the dataset changed since the run started" in capsys.readouterr().err
    assert main(["train", "resume", "--out", str(out), "--no-progress", "--allow-dataset-change"]) == 0
    assert [r["step"] for r in read_log(out)] == [1, 2]
