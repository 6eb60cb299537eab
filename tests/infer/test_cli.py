"""`intentionvla infer` on a real (small) LeRobot v3.0 dataset and a tiny checkpoint."""
import json

import numpy as np
import pytest
from safetensors.torch import load_file, save_file

from intentionvla.cli import main
from intentionvla.data.lerobot_v3 import LeRobotV3Writer
from intentionvla.model import save_tiny_checkpoint

LENGTH = 6


@pytest.fixture(scope="module")
def dataset_and_policy(tmp_path_factory):
    root = tmp_path_factory.mktemp("infer_cli")
    rng = np.random.default_rng(0)
    frames = {
        "observation.state": rng.normal(size=(LENGTH, 7)).astype(np.float32),
        "observation.joints": rng.normal(size=(LENGTH, 8)).astype(np.float32),
        "action": rng.normal(scale=0.01, size=(LENGTH, 7)).astype(np.float32),
        "observation.gt_boxes": np.full((LENGTH, 6, 4), np.nan, np.float32),
    }
    video = rng.integers(0, 256, (LENGTH, 64, 64, 3), dtype=np.uint8)
    meta = {"task_id": "phone_on_hand", "instruction": "I need to call my mom", "instruction_kind": "intention",
            "target_object": "phone", "placement_object": "hand", "object_names": ["phone", "hand"],
            "calibration": {}, "seed": 0}
    with LeRobotV3Writer(root / "ds", fps=10, cameras=("front",), image_shape=(64, 64)) as writer:
        writer.add_episode(frames, {"front": video}, meta)
        writer.finalize()
    policy = save_tiny_checkpoint(root / "ck", "intentionvla", chunk_size=4, num_inference_steps=2,
                                  max_reasoning_tokens=3)
    return root / "ds", policy, frames["action"]


def test_infer_prints_json(dataset_and_policy, capsys):
    ds, ck, actions = dataset_and_policy
    assert main(["infer", "--policy", str(ck), "--dataset", str(ds), "--episode", "0", "--frame", "4", "--json"]) == 0
    report = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert report["instruction"] == "I need to call my mom" and report["policy_type"] == "intentionvla"
    assert np.array(report["actions"]).shape == (4, 7)
    assert np.allclose(report["recorded_actions"], actions[4:8])  # 2 frames left in the episode
    assert set(report["timing"]) == {"vision_prefill_s", "decode_s", "query_s", "denoise_s", "total_s"}


def test_infer_prints_text_and_reuses_reasoning(dataset_and_policy, capsys):
    ds, ck, _ = dataset_and_policy
    assert main(["infer", "--policy", str(ck), "--dataset", str(ds), "--reasoning", "move left to phone",
                 "--warmup", "1"]) == 0
    out = capsys.readouterr().out
    assert "reasoning   'move left to phone' (given, free, 0 decode steps)" in out and "timing (ms)" in out


def test_infer_decodes_under_the_grammar_of_given_objects(dataset_and_policy, capsys):
    from intentionvla.core.grammar import named_pair

    ds, ck, _ = dataset_and_policy
    assert main(["infer", "--policy", str(ck), "--dataset", str(ds), "--objects", "phone, hand", "--json"]) == 0
    report = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert report["constrained"] and named_pair(report["reasoning"]) in (("phone", "hand"), ("hand", "phone"))
    assert report["reasoning"].endswith((" phone", " hand")) and report["stop_reason"] == "end_token"
    assert main(["infer", "--policy", str(ck), "--dataset", str(ds), "--objects", "phone,hand", "--free-decoding",
                 "--json"]) == 0
    report = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert not report["constrained"] and report["stop_reason"] == "max_tokens"
    assert main(["infer", "--policy", str(ck), "--dataset", str(ds), "--objects", " , "]) == 2
    assert "--objects" in capsys.readouterr().err


def test_registering_the_command_does_not_import_torch():
    import subprocess
    import sys

    code = "import sys, intentionvla.infer.cli; print('torch' in sys.modules, 'transformers' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.split() == ["False", "False"]


def test_bad_frame_is_one_clear_error(dataset_and_policy, capsys):
    ds, ck, _ = dataset_and_policy
    assert main(["infer", "--policy", str(ck), "--dataset", str(ds), "--frame", "99"]) == 2
    assert "frame 99 out of range" in capsys.readouterr().err
    assert main(["infer", "--policy", str(ds), "--dataset", str(ds)]) == 2
    assert "config.json" in capsys.readouterr().err


# Robustness (issue 12): a special token in free text is one error line (item 2), and
# --json output is standard JSON even when the actions are NaN (item 7).
def test_infer_cli_with_a_special_token_is_one_error_line(dataset_and_policy, capsys):
    ds, ck, _ = dataset_and_policy
    assert main(["infer", "--policy", str(ck), "--dataset", str(ds), "--reasoning", "move up to <|image_pad|>"]) == 2
    last = capsys.readouterr().err.splitlines()[-1]  # after transformers' weight-loading bar
    assert last.startswith("error: text 'move up to <|image_pad|>' contains the special token")


def test_infer_json_is_standard_json_when_actions_are_nan(dataset_and_policy, tmp_path, capsys):
    import shutil

    ds, ck, _ = dataset_and_policy
    broken = shutil.copytree(ck, tmp_path / "nan_ck")
    weights = load_file(str(broken / "model.safetensors"))
    save_file({k: v.fill_(float("nan")) for k, v in weights.items()}, str(broken / "model.safetensors"))
    assert main(["infer", "--policy", str(broken), "--dataset", str(ds), "--reasoning", "move up to phone",
                 "--json"]) == 1  # issue 45: printed for a look, but never a success
    out = capsys.readouterr()
    line = out.out.strip().splitlines()[-1]
    assert out.err.strip().splitlines()[-1] == ("error: the policy produced a non-finite action (NaN or inf): the "
                                                "checkpoint's weights or normalization are broken")

    def refuse(token):
        raise AssertionError(f"non-standard JSON token {token}")

    report = json.loads(line, parse_constant=refuse)
    assert report["actions"][0][0] is None


def test_a_normalization_range_of_1e308_is_refused(dataset_and_policy, tmp_path, capsys):
    """Issue 45, item 7: +-1e308 is finite, so it passed, and its range overflowed to inf."""
    import shutil

    ds, ck, _ = dataset_and_policy
    broken = shutil.copytree(ck, tmp_path / "huge_ck")
    stats = json.loads((broken / "normalization.json").read_text())
    dims = len(stats["features"]["action"]["min"])
    stats["features"]["action"].update(min=[-1e308] * dims, max=[1e308] * dims)
    (broken / "normalization.json").write_text(json.dumps(stats))
    assert main(["infer", "--policy", str(broken), "--dataset", str(ds), "--reasoning", "move up to phone"]) == 2
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert err.startswith("error: normalization stats for 'action' reach 1e+308, beyond the bound"), err
