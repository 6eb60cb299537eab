"""Your own objects and tasks (`--objects FILE`, `--tasks FILE`): merge, replacement, the
errors, the expert on a replaced look, a user task end to end, digests in results."""
from __future__ import annotations

import json

import numpy as np
import pytest
import yaml

from intentionvla.cli import main
from intentionvla.sim.catalog_files import catalog_files, digest
from intentionvla.sim.env import IntentionSimEnv
from intentionvla.sim.expert import run_expert_episode
from intentionvla.sim.objects import get_object
from intentionvla.sim.tasks import get_suite, get_task, list_suites

SKIN = [0.62, 0.45, 0.36, 1]
MITTEN_HAND = {  # a person's hand in a red mitten: a palm, one block of fingers, a thumb, a cuff
    "geoms": [
        {"type": "box", "size": [0.045, 0.04, 0.012], "pos": [0, 0, 0.012], "rgba": [0.7, 0.1, 0.1, 1]},
        {"type": "capsule", "size": [0.03, 0.02], "pos": [0.07, 0, 0.012], "euler": [1.5708, 0, 0],
         "rgba": [0.7, 0.1, 0.1, 1]},
        {"type": "capsule", "size": [0.01, 0.02], "pos": [0.01, 0.055, 0.01], "euler": [1.5708, 0, 0],
         "rgba": [0.7, 0.1, 0.1, 1]},
        {"type": "capsule", "size": [0.022, 0.04], "pos": [-0.1, 0, 0.022], "euler": [0, 1.5708, 0], "rgba": SKIN},
    ],
}
CRATE = {  # a low wooden crate in the storage box's place
    "description": "wooden crate",
    "geoms": [
        {"type": "box", "size": [0.095, 0.07, 0.003], "pos": [0, 0, 0.003], "rgba": [0.6, 0.45, 0.25, 1]},
        {"type": "box", "size": [0.095, 0.005, 0.03], "pos": [0, 0.065, 0.03], "rgba": [0.6, 0.45, 0.25, 1]},
        {"type": "box", "size": [0.095, 0.005, 0.03], "pos": [0, -0.065, 0.03], "rgba": [0.6, 0.45, 0.25, 1]},
        {"type": "box", "size": [0.005, 0.06, 0.03], "pos": [0.09, 0, 0.03], "rgba": [0.6, 0.45, 0.25, 1]},
        {"type": "box", "size": [0.005, 0.06, 0.03], "pos": [-0.09, 0, 0.03], "rgba": [0.6, 0.45, 0.25, 1]},
    ],
    "container": {"half": [0.08, 0.055], "floor": 0.006, "rim": 0.06},
}


def _yaml(path, data):
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def test_a_replaced_object_takes_the_new_look_and_its_copies_follow(tmp_path):
    objects = _yaml(tmp_path / "objects.yaml", {"real_hand": MITTEN_HAND})
    packaged = get_object("real_hand").geoms
    with catalog_files(objects=objects):
        assert [g["type"] for g in get_object("real_hand").geoms] == ["box", "capsule", "capsule", "capsule"]
        assert get_object("real_hand").surface == get_object("moving_hand").surface  # kept keys stay
        assert get_object("moving_hand").geoms == get_object("real_hand").geoms  # `like: real_hand` follows
        assert get_object("moving_hand").moving
        env = IntentionSimEnv(cameras=())
        env.reset(seed=0, options={"task": "phone_on_real_hand"})
        body = env.model.body("obj/real_hand").id
        assert int((env.model.geom_bodyid == body).sum()) == 4  # the scene is built from the new look
        env.close()
    assert get_object("real_hand").geoms == packaged  # the packaged catalog again


@pytest.mark.parametrize(("task", "name", "look"), [("phone_on_real_hand", "real_hand", MITTEN_HAND),
                                                     ("gluestick_in_storagebox", "storage_box", CRATE)])
def test_the_expert_still_succeeds_on_a_replaced_look(tmp_path, task, name, look):
    objects = _yaml(tmp_path / "objects.yaml", {name: look})
    with catalog_files(objects=objects):
        env = IntentionSimEnv(cameras=())
        wins = sum(run_expert_episode(env, task, seed=seed, record=False).success for seed in range(20))
        env.close()
    assert wins >= 19, f"{wins}/20"


def _user_task_files(tmp_path):
    objects = _yaml(tmp_path / "objects.yaml", {"crate": {**CRATE, "movable": False, "yaw": [-0.5, 0.5]}})
    tasks = _yaml(tmp_path / "tasks.yaml", {"tasks": {"rag_in_crate": {
        "group": "mine", "target": "rag", "placement": "crate", "relation": "in",
        "distractors": ["phone", "marker", "glue_stick"], "time_limit": 180,
        "direct": "Put the rag in the crate.", "unseen": ["The crate is where the cloth goes."]}}})
    return objects, tasks


def test_a_user_task_runs_end_to_end_with_the_expert(tmp_path, capsys):
    objects, tasks = _user_task_files(tmp_path)
    assert main(["sim", "tasks", "--json", "--objects", str(objects), "--tasks", str(tasks)]) == 0
    listed = json.loads(capsys.readouterr().out)
    assert "rag_in_crate" in [t["task_id"] for t in listed["tasks"]]
    assert [e["instruction"] for e in listed["suites"]["rag_in_crate"]] == ["Put the rag in the crate.",
                                                                            "The crate is where the cloth goes."]
    out = tmp_path / "expert.json"
    assert main(["sim", "expert-eval", "--suite", "rag_in_crate", "--episodes-per-task", "2", "--json", str(out),
                 "--objects", str(objects), "--tasks", str(tasks)]) == 0
    assert json.loads(out.read_text())["tasks"]["rag_in_crate"] == {"success_rate": 1.0, "episodes": 2}
    assert "rag_in_crate" not in list_suites()  # the run's files end with it


def test_results_record_the_files_sha256(tmp_path):
    from intentionvla.eval.runner import evaluate

    objects, tasks = _user_task_files(tmp_path)
    with catalog_files():
        results = evaluate("expert", "rag_in_crate", 1, objects=objects, tasks=tasks, progress=False)
    files = results["config"]["catalog_files"]
    assert files["objects"]["sha256"] == digest(objects) and files["tasks"]["sha256"] == digest(tasks)
    assert results["suites"]["rag_in_crate"]["trials"] == 1


def test_an_existing_task_takes_new_instructions(tmp_path):
    tasks = _yaml(tmp_path / "tasks.yaml", {"tasks": {"rag_on_hand": {"unseen": ["Wipe-up time, pass the cloth."]}}})
    with catalog_files(tasks=tasks):
        assert get_task("rag_on_hand").unseen == ("Wipe-up time, pass the cloth.",)
        assert get_task("rag_on_hand").direct == "Put the rag on the hand."
        assert "rag_on_hand" not in list_suites()  # a replaced task keeps its suites
        assert len(get_suite("unseen-instruction")) == 26


BAD_OBJECTS = [
    ({"mug": {"movable": True, "geoms": [], "colour": 1}}, "object 'mug': unknown key 'colour'"),
    ({"mug": {"movable": True}}, "object 'mug': key 'geoms' must be a non-empty list"),
    ({"mug": {"movable": True, "geoms": [{"type": "box", "size": [0.1, -1, 0.1], "pos": [0, 0, 0],
                                          "rgba": [1, 1, 1, 1]}]}}, "object 'mug' geom 0: key 'size'"),
    ({"mug": {"movable": True, "mass": "heavy", "geoms": [{"type": "sphere", "size": [0.02], "pos": [0, 0, 0.02],
                                                           "rgba": [1, 1, 1, 1]}]}}, "object 'mug': key 'mass'"),
    ({"plate": {"surface": {"center": [0, 0], "half": [0.1, 0.1]}}}, "object 'plate': key 'surface'"),
]


def _assert_one_error_line(capsys, flag: str, path, message: str) -> None:
    assert main(["sim", "tasks", flag, str(path)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: ") and "\n" not in err
    assert str(path) in err and message in err


@pytest.mark.parametrize(("entries", "message"), BAD_OBJECTS)
def test_a_bad_objects_file_is_one_error_line(tmp_path, capsys, entries, message):
    _assert_one_error_line(capsys, "--objects", _yaml(tmp_path / "objs.yaml", entries), message)


BAD_TASKS = [
    ({"tasks": {"x": {"group": "g", "target": "rag", "placement": "hand", "relation": "on", "time_limit": 10,
                      "direct": "d", "distractors": ["phone", "marker", "teapot"]}}}, "key 'distractors' names an unknown object 'teapot'"),
    ({"tasks": {"x": {"group": "g", "target": "rag", "placement": "phone", "relation": "on", "time_limit": 10,
                      "direct": "d", "distractors": ["charger", "marker", "glue_stick"]}}}, "key 'placement': 'phone' has no surface"),
    ({"tasks": {"x": {"group": "g", "target": "rag", "placement": "hand", "relation": "in", "time_limit": 10,
                      "direct": "d", "distractors": ["phone", "marker", "glue_stick"]}}}, "key 'placement': 'hand' is no container"),
    ({"tasks": {"rag_on_hand": {"time_limit": -5}}}, "task 'rag_on_hand': key 'time_limit' must be a positive"),
    ({"tasks": {"rag_on_hand": {"speed": 2}}}, "task 'rag_on_hand': unknown key 'speed'"),
    ({"task": {}}, "unknown key 'task'"),
]


@pytest.mark.parametrize(("data", "message"), BAD_TASKS)
def test_a_bad_tasks_file_is_one_error_line(tmp_path, capsys, data, message):
    _assert_one_error_line(capsys, "--tasks", _yaml(tmp_path / "tasks.yaml", data), message)
    assert "x" not in list_suites()  # nothing of the bad file stays in use


def test_a_missing_file_is_named(tmp_path, capsys):
    assert main(["sim", "tasks", "--objects", str(tmp_path / "nope.yaml")]) == 2
    assert "objects file not found" in capsys.readouterr().err


def test_replaced_geometry_moves_the_success_check(tmp_path):
    """The crate's container (half 0.08 x 0.055) replaces the storage box's for the check."""
    objects = _yaml(tmp_path / "objects.yaml", {"storage_box": CRATE})
    with catalog_files(objects=objects):
        assert np.allclose(get_object("storage_box").container["half"], [0.08, 0.055])
        assert get_object("storage_box").description == "wooden crate"
