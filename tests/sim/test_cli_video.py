import json

import numpy as np

from intentionvla.cli import main
from intentionvla.core.video import read_mp4, write_mp4


def test_mp4_round_trip(tmp_path):
    frames = np.zeros((5, 32, 48, 3), dtype=np.uint8)
    frames[:, :, :24] = (200, 30, 30)
    path = write_mp4(tmp_path / "clip.mp4", frames)
    back = read_mp4(path)
    assert back.shape == frames.shape
    assert np.abs(back.astype(int) - frames).mean() < 8


def test_sim_tasks_json(capsys):
    assert main(["sim", "tasks", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert len(data["tasks"]) == 20 and "train" in data["suites"]
    assert data["suite_splits"]["novel-object-test"] == "test" and data["suite_splits"]["novel-object"] == "dev"
    assert {r["split"] for r in data["tasks"] if r["group"].endswith("_test")} == {"test"}


def test_expert_eval_writes_json(tmp_path, capsys):
    out = tmp_path / "eval.json"
    assert main(["sim", "expert-eval", "--suite", "hri-static", "--episodes-per-task", "1", "--json", str(out)]) == 0
    result = json.loads(out.read_text())
    assert result["tasks"]["phone_on_real_hand"] == {"success_rate": 1.0, "episodes": 1}
    assert "phone_on_real_hand" in capsys.readouterr().out


def test_video_command(tmp_path):
    out = tmp_path / "ep.mp4"
    assert main(["sim", "video", "--task", "gluestick_on_hand", "--seed", "0", "--out", str(out), "--image-size", "64"]) == 0
    assert read_mp4(out).shape[1:] == (64, 64, 3)


def test_bad_names_give_one_line_errors(capsys):
    assert main(["sim", "expert-eval", "--suite", "nope", "--episodes-per-task", "1"]) == 2
    assert "unknown suite 'nope'" in capsys.readouterr().err
    assert main(["sim", "video", "--task", "nope", "--out", "/tmp/x.mp4"]) == 2
