"""Counterfactual pairs (annotate.formats.counterfactual_pairs): extra compact samples that
ask, on a frame, for another pair of the same scene, so the pair a reasoning leads with
must come from the instruction and cannot come from a memorized scene."""
from __future__ import annotations

import pytest

from intentionvla.annotate.formats import counterfactual_pairs, load_reasoning
from intentionvla.core.grammar import humanize
from intentionvla.core.prompts import prompt_for

TASKS = ["phone_on_hand", "rag_on_hand"]  # two pairs whose objects share the training scenes


@pytest.fixture(scope="module")
def two_pairs(tmp_path_factory):
    from intentionvla.annotate.pipeline import AnnotationPipeline, open_dataset
    from intentionvla.sim.record import record_dataset

    root = tmp_path_factory.mktemp("counterfactual") / "ds"
    record_dataset("train", 1, root, seed=0, tasks=TASKS, image_size=64)
    AnnotationPipeline(root, open_dataset(root), workers=1, progress=False).run()
    return root


def test_each_counterfactual_asks_for_another_pair_of_its_own_scene(two_pairs):
    from intentionvla.data.lerobot_v3 import LeRobotV3Dataset

    rows = load_reasoning(two_pairs)
    own = {int(r["episode_index"]): (humanize(r["target_name"]), humanize(r["placement_name"])) for r in rows}
    asks = {(humanize(r["target_name"]), humanize(r["placement_name"]), r["instruction"]) for r in rows}
    scenes = {e: {humanize(n) for n in LeRobotV3Dataset(two_pairs).episode_meta(e)["object_names"]} for e in own}
    samples = counterfactual_pairs(two_pairs, 1.0, seed=0)
    assert len(samples) == len(rows)  # share 1: every frame, each scene holding the other pair
    for s in samples:
        target, destination = s.target.removesuffix(":").split(" to ")
        assert s.open_ended and s.kind == "compact" and s.target.endswith(":")
        assert (target, destination) != own[s.episode_index] and {target, destination} <= scenes[s.episode_index]
        instruction = s.prompt.removesuffix(prompt_for("compact", "").lstrip())
        assert s.prompt == prompt_for("compact", instruction.strip())
        assert (target, destination, instruction.strip()) in asks  # an instruction that asks for that pair
    half = counterfactual_pairs(two_pairs, 0.5, seed=0)
    assert 0 < len(half) < len(samples) and half == counterfactual_pairs(two_pairs, 0.5, seed=0)  # seeded
    assert counterfactual_pairs(two_pairs, 0.0) == []
    with pytest.raises(ValueError, match="share must be in"):
        counterfactual_pairs(two_pairs, 1.5)


def test_stage1_adds_them_to_the_compact_samples_only_when_asked(two_pairs):
    from intentionvla.train.data import Stage1Dataset

    plain = Stage1Dataset.from_dataset(two_pairs)
    more = Stage1Dataset.from_dataset(two_pairs, counterfactual_pairs=1.0)
    extra = more.samples[len(plain.samples):]
    assert more.samples[:len(plain.samples)] == plain.samples and extra
    assert all(s.kind == "compact" and s.open_ended for s in extra)
    assert more[len(plain.samples)].open_ended and not plain[0].open_ended
    dropped = Stage1Dataset.from_dataset(two_pairs, drop=["compact"], counterfactual_pairs=1.0)
    assert all(s.kind != "compact" for s in dropped.samples)  # no compact format, no counterfactuals
