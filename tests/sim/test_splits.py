"""The frozen test split: its suites, its novelty (no near-copy of a training or grounding
look, no training hand's part), its instructions and its seeds stay apart from dev."""
from __future__ import annotations

import numpy as np
import pytest

from intentionvla.eval.results import EVAL_SUITES, TEST_SUITES
from intentionvla.eval.runner import TEST_SEED_OFFSET, plan_trials
from intentionvla.sim import novelty
from intentionvla.sim.env import IntentionSimEnv
from intentionvla.sim.expert import ScriptedExpert
from intentionvla.sim.objects import catalog_names, load_catalog
from intentionvla.sim.tasks import get_suite, get_task, list_suites, suite_split, suite_tasks


def _test_objects() -> dict:
    return {n: s for n, s in load_catalog().items() if s.split == "test"}


def _family(name: str) -> str:
    """An object and the entries that copy it with `like:` (moving_hand_wide -> hand_wide)."""
    return name.removeprefix("moving_")


def test_every_dev_suite_has_a_test_twin():
    assert set(TEST_SUITES) <= set(list_suites())
    for dev, test in zip(EVAL_SUITES, TEST_SUITES):
        assert suite_split(dev) == "dev" and suite_split(test) == "test"
        assert get_suite(test)
    assert suite_split("all-test") == "test"


def test_unseen_wording_test_has_five_new_instructions_per_task():
    tasks = suite_tasks("unseen-instruction-test")
    assert tasks == suite_tasks("id-direct")
    dev = {i for t in tasks for i in (get_task(t).direct, *get_task(t).intention, *get_task(t).unseen)}
    for task_id in tasks:
        items = [e.instruction for e in get_suite("unseen-instruction-test") if e.task_id == task_id]
        assert len(set(items)) >= 5
        assert not set(items) & dev
    styles = [e.instruction for e in get_suite("unseen-instruction-test")]
    assert any(i.endswith("?") for i in styles) and any(i.lower().startswith("you") for i in styles)
    assert min(map(len, styles)) < 20 and max(map(len, styles)) > 120  # short and long


def test_novel_object_test_destinations_are_new_shapes():
    tasks = suite_tasks("novel-object-test")
    assert len(tasks) >= 3
    catalog = load_catalog()
    for task_id in tasks:
        task = get_task(task_id)
        destination = catalog[task.placement]
        assert destination.split == "test"
        entries = [e for e in get_suite("novel-object-test") if e.task_id == task_id]
        assert len({e.instruction for e in entries}) >= 6  # the direct one and 5 more
        for name, other in catalog.items():
            if _family(name) == _family(task.placement):
                continue
            for look in novelty.looks(other):
                distance = novelty.layout_distance(destination.geoms, look)
                assert distance > novelty.NEAR_COPY, f"{task.placement} is a near-copy of {name} ({distance:.3f})"


def test_test_objects_take_no_training_or_grounding_colour():
    catalog = load_catalog()
    used = {tuple(np.round(g["rgba"][:3], 2)) for n, s in catalog.items() if s.split != "test"
            for look in novelty.looks(s) for g in look}
    for name, spec in _test_objects().items():
        for geom in spec.geoms:
            assert tuple(np.round(geom["rgba"][:3], 2)) not in used, name


def _hands(suite: str) -> list[str]:
    return [get_task(t).placement for t in suite_tasks(suite)]


@pytest.mark.parametrize("suite", ["hri-static-test", "hri-moving-test"])
def test_hri_test_hands_share_no_part_with_a_training_look(suite):
    catalog = load_catalog()
    hands = _hands(suite)
    assert len({_family(h) for h in hands}) >= 3
    training = [(n, look) for n, s in catalog.items() if s.kind == "hand" and s.split != "test"
                for look in novelty.looks(s)]
    assert len(training) >= 7  # the training hand's five looks, the dev hands
    for hand in hands:
        assert catalog[hand].kind == "hand" and catalog[hand].split == "test"
        for name, look in training:
            assert not novelty.near_parts(catalog[hand].geoms, look), f"{hand} repeats a part of {name}"
            assert novelty.layout_distance(catalog[hand].geoms, look) > novelty.NEAR_COPY
    if suite == "hri-moving-test":
        assert all(catalog[h].moves == ("reach", "carry") for h in hands)


def test_grounding_is_generic_and_copies_no_evaluated_object():
    """Grounding stands for what a pretrained VLM knows of common kinds: ten or more kinds,
    none a test kind, and no look a near-copy of an object any suite (dev or test)
    evaluates as a destination; its scenes never name an evaluated pair."""
    from intentionvla.sim.tasks import grounding_task

    catalog = load_catalog()
    grounding = {n: s for n, s in catalog.items() if s.grounding}
    assert len({s.kind for s in grounding.values()}) >= 10
    assert not {s.kind for s in grounding.values()} & {s.kind for s in _test_objects().values() if s.kind != "hand"}
    evaluated = {get_task(t).placement for suite in list_suites() for t in suite_tasks(suite)
                 if get_task(t).group != "in_distribution"}
    for name, spec in grounding.items():
        for look in novelty.looks(spec):
            for destination in evaluated:
                distance = novelty.layout_distance(catalog[destination].geoms, look)
                assert distance > novelty.NEAR_COPY, f"{name} is a near-copy of {destination} ({distance:.3f})"
    rng = np.random.default_rng(0)
    for k in range(200):
        assert grounding_task(k, rng).placement not in evaluated


def test_the_checks_catch_the_copies_they_are_for():
    """A recoloured copy of the evaluated plate, and the training hand's appearance 4 (which
    repeats the dev hand's palm and fingers): the checks must flag both (else a passing
    test above would mean nothing)."""
    catalog = load_catalog()
    recoloured = [{**g, "rgba": [0.9, 0.1, 0.1, 1]} for g in catalog["plate"].geoms]
    assert novelty.layout_distance(catalog["plate"].geoms, recoloured) < novelty.NEAR_COPY
    assert novelty.near_parts(catalog["real_hand"].geoms, catalog["hand"].appearance(4).geoms)
    moved = [{**g, "pos": list(np.add(g["pos"], [0.03, 0.0, 0.0]))} for g in catalog["plate"].geoms]
    assert novelty.layout_distance(catalog["plate"].geoms, moved) < 1e-9


def test_test_objects_stay_out_of_recordings_and_grounding():
    test_names = set(_test_objects())
    words = {n.replace("_", " ") for n in test_names}
    assert not words & set(catalog_names())
    assert not any(s.grounding for s in _test_objects().values())
    for suite in list_suites():
        if suite_split(suite) == "dev":
            used = {o for t in suite_tasks(suite) for o in (get_task(t).target, get_task(t).placement,
                                                            *get_task(t).distractors)}
            assert not used & test_names, suite


def test_recording_a_test_suite_is_refused(tmp_path):
    from intentionvla.sim.record import record_dataset

    with pytest.raises(ValueError, match="frozen test split"):
        record_dataset("novel-object-test", 1, tmp_path / "ds")
    assert not (tmp_path / "ds").exists()


def test_test_trial_seeds_lie_apart_from_dev_ones():
    for seed in (0, 1, 29):
        test = plan_trials(["id-direct-test", "novel-object-test"], 3, seed)
        dev = plan_trials(["id-direct", "novel-object"], 3, seed)
        assert min(t.seed for t in test) >= TEST_SEED_OFFSET
        assert max(t.seed for t in dev) < 2**31
    # the same tasks and instructions as dev, on other scenes
    assert ([(t.task, t.instruction) for t in plan_trials(["id-direct-test"], 2, 0)]
            == [(t.task, t.instruction) for t in plan_trials(["id-direct"], 2, 0)])


def test_a_moving_test_hand_moves_while_the_object_is_carried():
    env = IntentionSimEnv(cameras=())
    obs, info = env.reset(seed=4, options={"task": "phone_on_moving_hand_small"})
    expert = ScriptedExpert()
    expert.reset(env.task, np.random.default_rng(4))
    moved_while_held = False
    for _ in range(env.task.time_limit):
        before = info["object_poses"]["moving_hand_small"][:2].copy()
        obs, _, terminated, truncated, info = env.step(expert.act(obs, info))
        after = info["object_poses"]["moving_hand_small"][:2]
        moved_while_held |= info["grasped"] and np.linalg.norm(after - before) > 1e-3
        if terminated or truncated:
            break
    env.close()
    assert moved_while_held
    assert info["success"]  # the scripted expert follows the hand and still places it
