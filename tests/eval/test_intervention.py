"""`eval --intervene-object distractor`: the edit keeps the reasoning but its object, the
rollout records the first grasp, and followed_rate tells a policy that acts on its
reasoning from one that ignores it."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from intentionvla.core.grammar import compact_object, humanize
from intentionvla.eval.intervention import edit_reasoning, pick_substitute
from intentionvla.eval.policy import ExpertPolicy
from intentionvla.eval.runner import evaluate
from intentionvla.sim.tasks import get_task


def test_the_edit_swaps_only_the_object_the_arm_goes_to():
    assert edit_reasoning("move forward left down to glue stick", "glue_stick", "pencil_box", "hand") == \
        "move forward left down to pencil box"
    assert edit_reasoning("stay at glue stick", "glue_stick", "marker", "hand") == "stay at marker"
    assert edit_reasoning("move up to hand", "glue_stick", "marker", "hand") == "move up to hand"  # the placement stays
    chain = "The user wants to glue paper. The glue stick is at [10, 20]. move left to glue stick"
    assert edit_reasoning(chain, "glue_stick", "rag", "hand") == \
        "The user wants to glue paper. The rag is at [10, 20]. move left to rag"
    ecot = "1. The glue stick fixes the paper.\nglue stick [1, 2, 3, 4].\nglue stick to hand: move left to glue stick"
    assert edit_reasoning(ecot, "glue_stick", "rag", "hand") == \
        "1. The rag fixes the paper.\nrag [1, 2, 3, 4].\nrag to hand: move left to rag"  # every line, the pair too


def test_the_substitute_is_a_graspable_distractor_of_the_scene_drawn_from_the_seed():
    names, movable = ["phone", "hand", "charger", "rag", "marker"], [True, False, False, True, True]
    picks = {pick_substitute(names, movable, seed) for seed in range(40)}
    assert picks == {"rag", "marker"}
    assert pick_substitute(names, movable, 7) == pick_substitute(names, movable, 7)
    with pytest.raises(ValueError, match="no graspable distractor"):
        pick_substitute(["phone", "hand", "charger"], [True, False, False], 0)


class ReasoningExpert(ExpertPolicy):
    """The scripted expert steered by its reasoning, a policy that follows its reasoning by
    construction: asked to decode, it says "move down to <the task's target>"; given a
    reasoning, it goes for the object that reasoning names."""

    name = policy_type = "reasoning-expert"

    def infer(self, observation):
        info = observation["sim"]
        given = observation.get("reasoning")
        if given is None:  # decode only
            return {"actions": np.zeros((1, 7), np.float32), "reasoning": f"move down to {humanize(info['target_object'])}"}
        if self.seed is not None:
            from intentionvla.sim.tasks import get_task

            goal = next(n for n in info["object_names"] if humanize(n) == compact_object(given))
            task = dataclasses.replace(get_task(info["task"]), target=goal)
            self.expert.reset(task, np.random.default_rng(self.seed))
            self.seed = None
        return {**super().infer(observation), "reasoning": given}


def test_the_intervention_records_the_first_grasp_and_the_follow_rate():
    followed = evaluate(ReasoningExpert, "id-direct", 1, progress=False, intervene_object="distractor",
                        max_steps=60)
    records = followed["trials"]
    assert all(r["intervention"]["substitute"] != get_task(r["task"]).target for r in records)
    assert all(r["intervention"]["decoded"].startswith("move down to ") for r in records)
    assert sum(r["first_grasp"] == r["intervention"]["substitute"] for r in records) >= 5
    assert followed["suites"]["id-direct"]["followed_rate"] >= 5 / 6
    assert followed["config"]["intervene_object"] == "distractor"

    ignored = evaluate("expert", "id-direct", 1, progress=False, intervene_object="distractor", max_steps=60)
    assert ignored["suites"]["id-direct"]["followed_rate"] == 0.0  # the plain expert ignores its reasoning
    assert all(r["first_grasp"] == get_task(r["task"]).target for r in ignored["trials"])
    plain = evaluate("expert", "id-direct", 1, progress=False, max_steps=60)
    assert "followed_rate" not in plain["suites"]["id-direct"]
    assert {r["first_grasp"] for r in plain["trials"]} <= {"phone", "glue_stick", "marker", "rag", "pencil_box"}


def test_intervening_and_giving_the_reasoning_do_not_mix():
    with pytest.raises(ValueError, match="use one of them"):
        evaluate("expert", "id-direct", 1, progress=False, intervene_object="distractor", given_reasoning="")
    with pytest.raises(ValueError, match="--intervene-object must be one of distractor"):
        evaluate("expert", "id-direct", 1, progress=False, intervene_object="target")
