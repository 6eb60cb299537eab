"""Counterfactual pairs (annotate.formats.counterfactual_pairs): extra compact samples that
show a frame's instruction with another episode's image and train only its pair, so the
pair a reasoning leads with must come from the instruction, not from a memorized scene."""
from __future__ import annotations

import pytest

from intentionvla.annotate.formats import counterfactual_pairs, load_reasoning
from intentionvla.core.grammar import humanize
from intentionvla.core.prompts import prompt_for

TASKS = ["phone_on_hand", "rag_on_hand"]  # two pairs, one episode each


@pytest.fixture(scope="module")
def two_pairs(tmp_path_factory):
    from intentionvla.annotate.pipeline import AnnotationPipeline, open_dataset
    from intentionvla.sim.record import record_dataset

    root = tmp_path_factory.mktemp("counterfactual") / "ds"
    record_dataset("train", 1, root, seed=0, tasks=TASKS, image_size=64)
    AnnotationPipeline(root, open_dataset(root), workers=1, progress=False).run()
    return root


def test_each_counterfactual_shows_an_instruction_on_another_episodes_image(two_pairs):
    rows = load_reasoning(two_pairs)
    frames = {(int(r["episode_index"]), int(r["frame_index"])) for r in rows}
    asks = {r["instruction"]: (humanize(r["target_name"]), humanize(r["placement_name"]), int(r["episode_index"]))
            for r in rows}
    samples = counterfactual_pairs(two_pairs, 1.0, seed=0)
    assert len(samples) == len(rows)  # share 1: one for every frame
    for s in samples:
        instruction = s.prompt.removesuffix(prompt_for("compact", "").lstrip()).strip()
        target, destination, episode = asks[instruction]  # an instruction of the data, with the pair it asks for
        assert s.prompt == prompt_for("compact", instruction) and s.target == f"{target} to {destination}:"
        assert s.open_ended and s.kind == "compact"
        assert (s.episode_index, s.frame_index) in frames and s.episode_index != episode  # another episode's image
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
