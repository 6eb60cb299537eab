"""The named recipes (train.recipe): what each one sets in the stage-1 and stage-2 runs,
the checks made before any work, and `intentionvla train --config NAME` end to end."""
from __future__ import annotations

import dataclasses
import json

import pytest

from intentionvla.train.recipe import (READS_SCENE_FORMAT_WEIGHTS, RECIPES, policy_overrides, stage1_config,
                                       stage2_config)


def test_each_recipe_reaches_the_stage1_model_config():
    default = policy_overrides(RECIPES["demo"])  # the small preset with the pose head and the state
    assert default["pose"] == {"readout": "joint"} and default["use_state"] is True  # its objects: the data's
    assert default["backbone"] == {"small": {"lm_layers": 2}}
    assert policy_overrides(RECIPES["demo-8-layers"])["backbone"] == {"small": {"lm_layers": 8}}
    paper = policy_overrides(RECIPES["paper-tiny"])
    assert "pose" not in paper and "backbone" not in paper and "use_state" not in paper
    small = policy_overrides(dataclasses.replace(RECIPES["demo"], lm_layers=6, use_state=False))
    assert small["backbone"] == {"small": {"lm_layers": 6}} and "use_state" not in small


def test_the_reading_stage1_reaches_its_run_and_the_others_keep_the_papers(tmp_path):
    for name in ("demo", "reads-scene", "text-namer"):  # a stage 1 whose VLM reads the scene
        run = stage1_config(RECIPES[name], tmp_path / "ds", tmp_path / "s1")
        assert run.format_weights == READS_SCENE_FORMAT_WEIGHTS and run.group_formats and run.freeze_embeddings
        assert run.run_config()["group_formats"] and run.steps == 1000 and run.resume
    changed = stage1_config(dataclasses.replace(RECIPES["demo"], stage1_steps=7, stage1_freeze_embeddings=False),
                            tmp_path / "ds", tmp_path / "s1", "ecot", drop="compact")
    assert not changed.freeze_embeddings and changed.steps == 7
    assert changed.drop == ["compact"] and changed.policy_type == "ecot"
    for name in ("demo-8-layers", "tiny", "paper", "paper-tiny", "qwen2.5-vl", "sim-best"):  # an equal mix, the whole LM
        paper = stage1_config(RECIPES[name], tmp_path / "ds", tmp_path / "s1")
        assert paper.format_weights == {} and not paper.group_formats and not paper.freeze_embeddings
        assert "group_formats" not in paper.run_config()


def test_the_default_learns_the_pair_from_the_words_and_baselines_name_from_their_own_states(tmp_path):
    from intentionvla.train.recipe import for_policy_type

    assert stage1_config(RECIPES["demo"], tmp_path / "ds", tmp_path / "s1").counterfactual_pairs == 1.0
    assert stage1_config(RECIPES["text-namer"], tmp_path / "ds", tmp_path / "s1").counterfactual_pairs == 0.0
    assert for_policy_type(RECIPES["demo"], "intentionvla") == RECIPES["demo"]
    for baseline in ("action-only", "pi0"):  # no reasoning: the classifier over its states
        own = for_policy_type(RECIPES["demo"], baseline)
        assert (own.pose_namer, own.stage1_counterfactual_pairs) == ("vlm", 0.0)
    ecot = for_policy_type(RECIPES["demo"], "ecot")  # its chain ends with the pair: it names them itself
    assert (ecot.pose_namer, ecot.stage1_counterfactual_pairs) == ("reasoning", 0.0)
    assert for_policy_type(RECIPES["text-namer"], "action-only").pose_namer == "text"  # a named option stays


def test_the_pose_namer_labels_and_chunk_execution_reach_stage2(tmp_path):
    default = stage2_config(RECIPES["demo"], tmp_path / "ds", tmp_path / "s1", tmp_path / "policy")
    assert default.namer == "reasoning" and default.run_config()["namer"] == "reasoning"  # the decoded pair
    assert default.init == str(tmp_path / "s1") and default.pose_labels == "annotation"  # no simulator truth
    assert default.steps_per_chunk == 8 and default.frame_stride == 2
    text = stage2_config(RECIPES["text-namer"], tmp_path / "ds", tmp_path / "s1", tmp_path / "p")
    assert text.namer == "text"  # the option, by its name
    for name in ("demo-8-layers", "reads-scene", "paper-tiny", "sim-best"):  # the VLM's classifier names
        classifier = stage2_config(RECIPES[name], tmp_path / "ds", tmp_path / "s1", tmp_path / "p")
        assert classifier.namer == "" and "namer" not in classifier.run_config()
    best = stage2_config(RECIPES["sim-best"], tmp_path / "ds", tmp_path / "s1", tmp_path / "p")
    assert best.pose_labels == "environment_state" and best.steps == 4000  # the simulator's diagnostic recipe
    four = stage2_config(dataclasses.replace(RECIPES["demo"], steps_per_chunk=4), tmp_path / "ds", tmp_path / "s1",
                         tmp_path / "p")
    assert four.steps_per_chunk == 4


@pytest.mark.parametrize("change, message", [
    ({"pose_namer": "llm"}, "--pose-namer must be one of"),
    ({"object_poses": False}, "needs --object-poses"),
    ({"refine_localizer": True}, "needs --pose-labels environment_state"),
    ({"ground_scenes": 10}, "add --refine-localizer"),
    ({"stage2_steps": 0}, "--stage2-steps must be >= 1"),
    ({"preset": "qwen2.5-vl"}, "needs --model-path"),
])
def test_a_bad_recipe_is_refused_naming_the_setting(change, message):
    with pytest.raises(ValueError, match=message):
        dataclasses.replace(RECIPES["demo"], **change).validate()
    for recipe in RECIPES.values():
        if recipe.preset != "qwen2.5-vl":
            recipe.validate()  # every named recipe is valid as it stands


def test_the_train_command_refuses_bad_input_before_any_work(tmp_path, capsys):
    from intentionvla.cli import main

    out = tmp_path / "never"
    assert main(["train", "--config", "huge", "--dataset", str(tmp_path), "--out", str(out)]) == 2
    assert "--config must be one of tiny, demo" in capsys.readouterr().err
    assert main(["train", "--config", "demo", "--out", str(out)]) == 2
    assert "--dataset and --out are required" in capsys.readouterr().err
    assert main(["train", "--config", "demo", "--dataset", str(tmp_path), "--out", str(out)]) == 2
    assert "no meta/info.json" in capsys.readouterr().err
    assert main(["train", "--config", "demo", "--dataset", str(tmp_path), "--out", str(out), "--lm-layers", "-1"]) == 2
    assert not out.exists()


def test_train_config_tiny_trains_both_stages_and_resumes(tmp_path, capsys):
    """`intentionvla train --config tiny` on a recorded, annotated dataset: stage 1 in
    DIR/stage1, the policy in DIR/policy, the times beside it; the same command again only
    re-reads the finished stages."""
    from intentionvla.annotate.pipeline import AnnotationPipeline, open_dataset
    from intentionvla.cli import main
    from intentionvla.sim.record import record_dataset

    root = tmp_path / "dataset"
    record_dataset("train", 1, root, seed=0, tasks=["phone_on_hand"], image_size=64)
    AnnotationPipeline(root, open_dataset(root), workers=1, progress=False).run()
    argv = ["train", "--config", "tiny", "--dataset", str(root), "--out", str(tmp_path / "run"), "--no-progress"]
    assert main(argv) == 0
    assert "$ intentionvla train --config tiny --dataset" in capsys.readouterr().out  # the command, by name
    saved = json.loads((tmp_path / "run" / "policy" / "config.json").read_text())
    assert saved["extra"]["stage"] == 2 and saved["extra"]["train"]["init"] == str(tmp_path / "run" / "stage1")
    times = json.loads((tmp_path / "run" / "policy-train.json").read_text())
    assert set(times) == {"stage1_s", "stage2_s"}
    assert main(argv) == 0  # done: re-read, not retrained
    assert json.loads((tmp_path / "run" / "policy-train.json").read_text()) == times
