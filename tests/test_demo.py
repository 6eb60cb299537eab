"""`make demo` end to end at toy scale: every stage runs, leaves the policy, the results
(with the documented schema) and the report, and a re-run resumes instead of redoing."""
import json

import pytest

from intentionvla.demo import EVAL_SUITES, main


@pytest.mark.slow
def test_demo_runs_every_stage_and_resumes(tmp_path, capsys):
    args = ["--config", "tiny", "--out", str(tmp_path), "--test-suites", "hri-static-test", "--test-trials", "1"]
    assert main(args) == 0
    results = json.loads((tmp_path / "results.json").read_text())
    assert set(results["suites"]) == set(EVAL_SUITES.split(",")) | {"hri-static-test"}  # dev and test together
    assert results["suites"]["hri-static-test"]["trials"] == 3 and "interval95" in results["suites"]["id-direct"]
    for entry in results["suites"].values():
        assert 0.0 <= entry["success_rate"] <= 1.0 and entry["trials"] >= 1
    assert (tmp_path / "policy" / "model.safetensors").is_file()
    policy = json.loads((tmp_path / "policy" / "config.json").read_text())["policy"]
    assert (policy["action_space"], policy["ddim_init_noise"]) == ("relative", 0.0)  # rung 0's recipe
    report = (tmp_path / "report" / "report.md").read_text()
    assert "Table I" in report and "intentionvla" in report
    capsys.readouterr()
    assert main(args) == 0  # everything is done: the re-run only resumes / skips
    assert "results exist, skipping" in capsys.readouterr().out


@pytest.mark.slow
def test_demo_baselines_are_trained_and_evaluated_on_the_same_suites(tmp_path):
    """--baselines: each policy type gets its own stage 1, stage 2 and results, on the suites
    asked for (one here, so that ECoT's free decode of a toy model fits the test)."""
    assert main(["--config", "tiny", "--out", str(tmp_path), "--suites", "id-direct",
                 "--baselines", "ecot,action-only,pi0"]) == 0
    for label in ("ecot", "action-only", "pi0"):
        config = json.loads((tmp_path / f"policy-{label}" / "config.json").read_text())
        assert config["policy_type"] == label
        results = json.loads((tmp_path / f"results-{label}.json").read_text())
        assert set(results["suites"]) == {"id-direct"}
    assert set(json.loads((tmp_path / "results.json").read_text())["suites"]) == {"id-direct"}
    report = (tmp_path / "report" / "report.md").read_text()
    assert all(label in report for label in ("intentionvla", "ecot", "action-only", "pi0"))


def test_dev_and_test_results_merge_into_one_file():
    from intentionvla.demo import merge_results

    dev = {"suites": {"id-direct": {"trials": 4}}, "trials": [{"suite": "id-direct"}],
           "config": {"label": "x", "suites": ["id-direct"], "trials": 4, "seed": 0}}
    test = {"suites": {"id-direct-test": {"trials": 10}}, "trials": [{"suite": "id-direct-test"}] * 2,
            "config": {"label": "x", "suites": ["id-direct-test"], "trials": 10, "seed": 0}}
    merged = merge_results([dev, test])
    assert list(merged["suites"]) == ["id-direct", "id-direct-test"] and len(merged["trials"]) == 3
    assert merged["config"]["suites"] == ["id-direct", "id-direct-test"]
    assert [p["trials"] for p in merged["config"]["parts"]] == [4, 10]


def test_a_named_config_sets_the_defaults_and_flags_override_it():
    from intentionvla.demo import DEMO_CONFIGS, _parse
    from intentionvla.train.recipe import RECIPES, recipe_fields

    assert set(DEMO_CONFIGS) == set(RECIPES)  # every recipe has its demo
    for name, demo in DEMO_CONFIGS.items():
        assert recipe_fields(demo) == RECIPES[name]  # the demo trains the recipe of its name
    paper = _parse(["--config", "paper-tiny"])
    assert paper == DEMO_CONFIGS["paper-tiny"] and paper.preset == "tiny" and not paper.object_poses
    tuned = _parse(["--config=paper-tiny", "--stage2-steps", "100", "--object-poses"])
    assert (tuned.preset, tuned.episodes_per_task, tuned.stage2_steps, tuned.object_poses) == ("tiny", 4, 100, True)
    assert _parse([]) == DEMO_CONFIGS["demo"] and _parse(["--preset", "tiny"]).episodes_per_task == 40  # backbone only
    assert (_parse([]).stage2_steps, _parse(["--config", "demo-8-layers"]).stage2_steps) == (1600, 2000)
    assert _parse([]).appearances == "varied" and _parse([]).stage2_frame_stride == 2
    assert _parse(["--stage1-format-weights.spatial", "3"]).stage1_format_weights["spatial"] == 3.0
    assert _parse([]).stage1_format_weights["spatial"] == 2.0  # the flag changed a copy
    with pytest.raises(SystemExit, match="--config must be one of tiny, demo, text-namer, demo-8-layers, "
                                         "reads-scene, sim-best, paper, paper-tiny, qwen2.5-vl"):
        _parse(["--config", "huge"])
    with pytest.raises(SystemExit, match="--pose-namer must be one of 'vlm', 'text', 'reasoning'"):
        _parse(["--pose-namer", "llm"])  # checked before any step
    with pytest.raises(SystemExit, match="needs --object-poses"):
        _parse(["--config", "paper-tiny", "--pose-namer", "text"])
