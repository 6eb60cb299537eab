"""The closed-loop harness on the real simulator: a tiny random policy and the scripted expert."""
from __future__ import annotations

import json
import re
from pathlib import Path

import av
import numpy as np
import pytest

from intentionvla.eval.results import EVAL_SUITES
from intentionvla.eval.runner import evaluate, parse_suites, plan_trials, trial_seed
from intentionvla.sim.tasks import list_suites

SUITES = "hri-static,hri-moving"  # one task each: the cheapest real suites
FAST = {"trials": 2, "max_steps": 3, "steps_per_chunk": 2, "progress": False}


def _outcomes(results: dict) -> list[dict]:
    """Trial records without wall-clock timings (those legitimately differ between runs)."""
    return [{k: v for k, v in t.items() if k != "mean_inference_s"} for t in results["trials"]]


@pytest.fixture(scope="module")
def tiny_results(tiny_checkpoint: Path) -> dict:
    return evaluate(str(tiny_checkpoint), SUITES, seed=3, workers=1, **FAST)


def test_results_schema(tiny_results: dict, tiny_checkpoint: Path) -> None:
    assert list(tiny_results["suites"]) == ["hri-static", "hri-moving"]
    for suite in tiny_results["suites"].values():
        assert set(suite) >= {"success_rate", "trials", "mean_inference_s", "tasks"}
        assert suite["trials"] == 2 and 0.0 <= suite["success_rate"] <= 1.0
        assert suite["mean_inference_s"] > 0
        assert all(set(t) == {"success_rate", "grasp_rate", "placed_rate", "closest_approach_m", "trials",
                              "successes", "interval95"}
                   and t["trials"] == 2
                   for t in suite["tasks"].values())
    assert len(tiny_results["trials"]) == 4
    for rec in tiny_results["trials"]:
        assert rec["steps"] == 3  # max_steps; a random policy does not succeed in 3 steps
        assert rec["inference_calls"] == 2  # steps 0 and 2 with steps_per_chunk=2
        assert len(rec["final_state"]) == 7 and isinstance(rec["instruction"], str)
        assert rec["grasped"] is False  # nothing is grasped in 3 steps from the start pose
        assert 0.02 < rec["min_target_distance_m"] <= rec["start_target_distance_m"] < 1.0
        assert rec["placed"] is False and rec["final_placement_distance_m"] > 0.05  # still where it was set
    config = tiny_results["config"]
    assert config["policy"] == str(tiny_checkpoint)
    assert config["policy_type"] == config["label"] == "intentionvla"
    assert (config["trials"], config["seed"], config["steps_per_chunk"], config["max_steps"]) == (2, 3, 2, 3)
    assert set(config["versions"]) >= {"intentionvla", "torch", "transformers", "mujoco"}
    assert config["hardware"]["cores"] >= 1 and config["date"]
    json.dumps(tiny_results)  # JSON-able as a whole


def test_same_seed_reproduces_across_worker_counts(tiny_results: dict, tiny_checkpoint: Path) -> None:
    two_workers = evaluate(str(tiny_checkpoint), SUITES, seed=3, workers=2, **FAST)
    assert _outcomes(two_workers) == _outcomes(tiny_results)
    assert two_workers["suites"].keys() == tiny_results["suites"].keys()


def test_other_seed_gives_other_rollouts(tiny_results: dict, tiny_checkpoint: Path) -> None:
    other = evaluate(str(tiny_checkpoint), "hri-static", seed=4, workers=1, **FAST)
    mine = [t for t in tiny_results["trials"] if t["suite"] == "hri-static"]
    assert [t["seed"] for t in other["trials"]] != [t["seed"] for t in mine]
    assert [t["final_state"] for t in other["trials"]] != [t["final_state"] for t in mine]


def test_temporal_ensemble_queries_every_step(tiny_checkpoint: Path) -> None:
    res = evaluate(str(tiny_checkpoint), "hri-static", trials=1, max_steps=3, temporal_ensemble=True, progress=False)
    assert res["trials"][0]["inference_calls"] == 3
    assert res["config"]["temporal_ensemble"] is True and res["config"]["ensemble_decay"] == 0.01
    whole_chunk = evaluate(str(tiny_checkpoint), "hri-static", trials=1, max_steps=3, progress=False)
    assert whole_chunk["trials"][0]["inference_calls"] == 1  # one chunk of 4 covers 3 steps


def test_expert_adapter_succeeds_and_writes_videos(tmp_path: Path) -> None:
    res = evaluate("expert", "hri-static", trials=2, video_dir=tmp_path, progress=False)
    assert res["suites"]["hri-static"]["success_rate"] == 1.0
    assert res["suites"]["hri-static"]["grasp_rate"] == 1.0  # no hand-over without a grasp
    assert all(rec["min_target_distance_m"] < 0.03 for rec in res["trials"])
    assert res["suites"]["hri-static"]["placed_rate"] == 1.0
    assert all(rec["final_placement_distance_m"] < 0.05 for rec in res["trials"])  # on the person's palm
    assert res["config"]["policy_type"] == res["config"]["label"] == "scripted-expert"
    videos = sorted(tmp_path.glob("*.mp4"))
    assert len(videos) == 2
    for rec in res["trials"]:
        video = tmp_path / f"hri-static__phone_on_real_hand__seed{rec['seed']}__success.mp4"
        assert video in videos
        with av.open(str(video)) as container:
            assert sum(1 for _ in container.decode(video=0)) == rec["steps"] + 1  # first frame + one per step


def test_resume_reuses_logged_trials(tmp_path: Path) -> None:
    log = tmp_path / "run.partial.jsonl"
    first = evaluate("expert", "hri-static", trials=2, max_steps=2, resume_log=log, progress=False)
    lines = log.read_text().splitlines()
    assert len(lines) == 2
    edited = json.loads(lines[0]) | {"steps": 999}  # proof that this record is read, not re-run
    log.write_text(json.dumps(edited) + "\n" + '{"cut short by a cra')
    again = evaluate("expert", "hri-static", trials=2, max_steps=2, resume_log=log, progress=False)
    assert again["trials"][0]["steps"] == 999
    assert _outcomes(again)[1] == _outcomes(first)[1]  # re-run, same outcome
    assert [json.loads(line)["steps"] for line in log.read_text().splitlines()] == [999, first["trials"][1]["steps"]]


def test_plan_spreads_trials_over_instructions() -> None:
    plan = plan_trials(["unseen-instruction"], trials=10, seed=0)
    per_task = {}
    for spec in plan:
        per_task.setdefault(spec.task, []).append(spec.instruction)
    assert len(per_task) == 6
    for instructions in per_task.values():  # the paper's setting: 5 instructions x 2 rollouts
        assert len(instructions) == 10 and len(set(instructions)) == 5
        assert all(instructions.count(i) == 2 for i in instructions)
    assert all(s.instruction_kind == "unseen" for s in plan)
    assert plan[3].seed == trial_seed(0, "unseen-instruction", plan[3].task, plan[3].trial)
    assert len({s.seed for s in plan}) == len(plan)


class _HoldStill:
    """A custom policy through the plug-in path: zero motion, gripper open; `width` wrong on purpose."""

    name = policy_type = "hold-still"
    camera = None  # reads no image

    def __init__(self, width: int = 7) -> None:
        self.width = width

    def reset(self, seed: int) -> None:
        pass

    def infer(self, observation: dict) -> dict:
        actions = np.zeros((5, self.width), np.float32)
        actions[:, -1] = 1.0
        return {"actions": actions, "reasoning": "stay"}


def test_custom_policy_factory_and_failures_name_the_trial() -> None:
    res = evaluate(_HoldStill, "hri-static", trials=1, max_steps=6, progress=False)
    rec = res["trials"][0]
    assert (rec["success"], rec["steps"], rec["inference_calls"], rec["reasoning"]) == (False, 6, 2, "stay")
    assert res["config"]["label"] == "hold-still"
    with pytest.raises(RuntimeError, match=r"trial hri-static/phone_on_real_hand #0 .*expected \(H, 7\)"):
        evaluate(lambda: _HoldStill(width=6), "hri-static", trials=1, max_steps=2, progress=False)


def test_all_expands_to_the_report_suites() -> None:
    assert set(EVAL_SUITES) <= set(list_suites())
    assert parse_suites("hri-moving,all") == ["hri-moving", *(s for s in EVAL_SUITES if s != "hri-moving")]


def test_bad_arguments_raise_clear_errors(tiny_checkpoint: Path, tmp_path: Path) -> None:
    with pytest.raises(ValueError, match=re.escape("unknown suite(s) ['nope']")):
        evaluate("expert", "hri-static,nope", trials=1)
    with pytest.raises(FileNotFoundError, match="policy checkpoint folder not found"):
        evaluate(str(tmp_path / "missing"), "hri-static", trials=1)
    with pytest.raises(ValueError, match="trials must be >= 1"):
        evaluate("expert", "hri-static", trials=0)
    with pytest.raises(ValueError, match="steps_per_chunk"):
        evaluate("expert", "hri-static", trials=1, steps_per_chunk=0)
    with pytest.raises(ValueError, match="unknown ablation tag"):
        evaluate("expert", "hri-static", trials=1, ablation="bogus")
    with pytest.raises(ValueError, match=r"in none of the suites"):
        evaluate("expert", "hri-static", trials=1, instructions={"phone_on_hand": ["hand me the phone"]})


def test_a_given_reasoning_replaces_decoding_on_every_call(tiny_checkpoint: Path) -> None:
    """`given_reasoning` (what the reasoning adds): every call conditions on the text, none
    is decoded, and the results say so."""
    one = {**FAST, "trials": 1, "seed": 3}
    own = evaluate(str(tiny_checkpoint), "hri-static", **one)
    given = evaluate(str(tiny_checkpoint), "hri-static", given_reasoning="move up to phone", **one)
    none = evaluate(str(tiny_checkpoint), "hri-static", given_reasoning="", **one)
    assert given["trials"][0]["reasoning"] == "move up to phone" and none["trials"][0]["reasoning"] == ""
    assert own["trials"][0]["fresh_reasonings"] == 2 and given["trials"][0]["fresh_reasonings"] == 0
    assert (own["config"]["given_reasoning"], none["config"]["given_reasoning"]) == (None, "")
    assert given["trials"][0]["final_state"] != none["trials"][0]["final_state"]  # the text reaches the DiT
