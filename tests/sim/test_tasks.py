import json

import pytest

from intentionvla.sim.tasks import (
    get_suite,
    get_task,
    list_suites,
    list_tasks,
    load_instruction_file,
    suite_tasks,
)

ID_TASKS = ["phone_on_hand", "gluestick_on_hand", "marker_on_hand", "phone_on_charger", "rag_on_hand",
            "pencilbox_on_hand"]


def test_registry_matches_the_paper_protocol():
    assert suite_tasks("id-direct") == ID_TASKS
    assert suite_tasks("novel-object") == ["marker_in_pencilbox_big", "rag_on_plate", "gluestick_in_storagebox"]
    assert suite_tasks("hri-static") == ["phone_on_real_hand"] and suite_tasks("hri-moving") == ["phone_on_moving_hand"]
    for tid in ID_TASKS:
        task = get_task(tid)
        assert len(task.intention) >= 10 and len(task.unseen) == 5
        assert not set(task.intention) & set(task.unseen)
    assert get_task("phone_on_charger").direct == "Put the phone on the charger."
    assert "My phone is out of battery." in get_task("phone_on_charger").intention
    assert get_task("rag_on_plate").unseen == ("I need to clean the dish.",)
    assert get_task("phone_on_moving_hand").intention == ("I want to call my friend.",)


def test_unseen_instructions_never_in_train():
    train = get_suite("train")
    assert {e.instruction_kind for e in train} == {"direct", "intention"}
    assert {e.task_id for e in train} == set(ID_TASKS)
    unseen = {i for t in list_tasks() for i in get_task(t).unseen}
    assert not unseen & {e.instruction for e in train}


def test_suite_kinds_and_all():
    assert all(e.instruction_kind == "unseen" for e in get_suite("unseen-instruction"))
    assert len(get_suite("unseen-instruction")) == 30
    dev = {t for t in list_tasks() if not get_task(t).is_test}
    assert {e.task_id for e in get_suite("all")} == dev
    assert {e.task_id for e in get_suite("all-test")} == (set(list_tasks()) - dev) | {
        t for t in dev if get_task(t).group == "in_distribution"}
    assert set(list_suites()) >= {"id-direct", "id-intention", "unseen-instruction", "novel-object",
                                  "hri-static", "hri-moving", "train", "all"}


def test_unknown_names_list_valid_ones():
    with pytest.raises(ValueError, match="phone_on_hand"):
        get_task("phone_on_head")
    with pytest.raises(ValueError, match="id-direct"):
        get_suite("nope")


def test_instruction_file_replaces_suite_instructions(tmp_path):
    path = tmp_path / "mine.yaml"
    path.write_text("phone_on_charger:\n  - My phone is nearly flat.\n  - Top up my phone.\n")
    entries = get_suite("unseen-instruction", load_instruction_file(path))
    mine = [e for e in entries if e.task_id == "phone_on_charger"]
    assert [e.instruction for e in mine] == ["My phone is nearly flat.", "Top up my phone."]
    assert all(e.instruction_kind == "unseen" for e in mine)
    assert len(entries) == 30 - 5 + 2
    json_path = tmp_path / "mine.json"
    json_path.write_text(json.dumps({"rag_on_plate": ["Wipe the plate."]}))
    assert load_instruction_file(json_path) == {"rag_on_plate": ["Wipe the plate."]}
    with pytest.raises(ValueError, match="not in suite"):
        get_suite("id-direct", load_instruction_file(json_path))


@pytest.mark.parametrize("text, match", [
    ("phone_on_head: [hi]", "unknown task 'phone_on_head'"),
    ("phone_on_hand: hello", "non-empty list"),
    ("phone_on_hand: []", "non-empty list"),
    ("phone_on_hand: ['ok', '  ']", "item 1 must be a non-empty string"),
    ("phone_on_hand: [3]", "item 0"),
    ("- a\n- b", "must map task ids"),
    ("phone_on_hand: [unclosed", "not valid"),
])
def test_malformed_instruction_files(tmp_path, text, match):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(ValueError, match=match):
        load_instruction_file(path)


def test_missing_instruction_file(tmp_path):
    with pytest.raises(FileNotFoundError):
        load_instruction_file(tmp_path / "missing.yaml")


def test_grounding_objects_stay_out_of_recordings_and_grounding_scenes_hold_one_object_per_kind():
    import numpy as np

    from intentionvla.sim.objects import catalog_names, kind_name, load_catalog
    from intentionvla.sim.tasks import grounding_task

    grounding = {n for n, spec in load_catalog().items() if spec.grounding}
    assert grounding and not grounding & set(catalog_names())
    assert "plate white" not in catalog_names() and "plate" in catalog_names()
    assert kind_name("plate_white") == kind_name("plate") == "plate" and kind_name("real hand") == "hand"
    rng = np.random.default_rng(0)
    for k in range(30):
        task = grounding_task(k, rng)
        scene = (task.target, task.placement, *task.distractors)
        assert task.placement in grounding and task.group == "grounding" and len(task.distractors) == 3
        assert len({kind_name(n) for n in scene}) == len(scene)
        assert load_catalog()[task.target].description in task.direct or task.target.replace("_", " ") in task.direct
    with pytest.raises(ValueError, match="unknown object"):
        kind_name("teapot")
