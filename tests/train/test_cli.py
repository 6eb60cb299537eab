"""`train collect-poses` and `train collect-grounding` hand their typed configs' values to
eval.pose_frames (the collectors themselves: test_pose_head.py)."""
from intentionvla.cli import main


def _summary(**extra):
    return {"frames": 3, "rollouts": 1, "successes": 0, **extra}


def test_the_frame_collectors_get_the_flags_and_their_defaults(monkeypatch, tmp_path, capsys):
    from intentionvla.eval import pose_frames

    calls = []
    monkeypatch.setattr(pose_frames, "collect_pose_frames",
                        lambda *args, **kwargs: calls.append(("poses", args, kwargs)) or _summary())
    monkeypatch.setattr(pose_frames, "collect_grounding_frames",
                        lambda *args, **kwargs: calls.append(("grounding", args, kwargs)) or _summary(objects=["cup"]))
    out = str(tmp_path / "f.safetensors")
    assert main(["train", "collect-poses", "--policy", "p", "--out", out]) == 0
    assert main(["train", "collect-poses", "--policy", "p", "--out", out, "--suites", "hri-static,", "--trials", "2",
                 "--seed", "3", "--every", "4", "--no-progress"]) == 0
    assert main(["train", "collect-grounding", "--policy", "p", "--out", out]) == 0
    assert main(["train", "collect-grounding", "--policy", "p", "--out", out, "--episodes", "5", "--seed", "9",
                 "--every", "1", "--no-progress"]) == 0
    assert calls == [
        ("poses", ("p", ["id-direct", "id-intention"], 6, 1, 2, out), {"progress": True}),
        ("poses", ("p", ["hri-static"], 2, 3, 4, out), {"progress": False}),
        ("grounding", ("p", 420, pose_frames.GROUNDING_SEED, pose_frames.GROUNDING_EVERY, out), {"progress": True}),
        ("grounding", ("p", 5, 9, 1, out), {"progress": False}),
    ]
    assert "-> " + out in capsys.readouterr().out
