"""Scene variation (`eval --randomize`): drawn from the trial's seed, bounded, the layout
untouched, the calibration following the camera, recorded per trial."""
from __future__ import annotations

import numpy as np
import pytest

from intentionvla.sim import variation
from intentionvla.sim.env import IntentionSimEnv

ALL = ("lighting", "texture", "camera")


def test_factors_are_checked():
    assert variation.parse_factors("camera, lighting") == ("lighting", "camera")
    assert variation.parse_factors(None) == ()
    with pytest.raises(ValueError, match="unknown --randomize factor.*'fog'.*lighting, texture, camera"):
        variation.parse_factors("lighting,fog")


def test_the_draw_is_the_seeds_and_stays_in_bounds():
    env = IntentionSimEnv(image_size=64, randomize=ALL)
    draws = []
    for seed in (3, 3, 4):
        env.reset(seed=seed, options={"task": "phone_on_hand"})
        draws.append(env.variation)
    assert draws[0] == draws[1] and draws[0] != draws[2]
    for seed in range(30):
        env.reset(seed=seed, options={"task": "phone_on_hand"})
        v = env.variation
        assert np.linalg.norm(v["camera_shift_m"]) <= variation.CAMERA_SHIFT_M + 1e-9
        assert 0 <= v["camera_turn"][3] <= np.deg2rad(variation.CAMERA_TURN_DEG) + 1e-9
        assert v["table_material"] in variation.TABLE_MATERIALS
        assert all(variation.LIGHT_SCALE[0] <= s <= variation.LIGHT_SCALE[1] for s in v["light_scale"])
    env.close()


def test_it_changes_the_picture_not_the_scene_and_the_calibration_follows():
    plain, varied = IntentionSimEnv(image_size=64), IntentionSimEnv(image_size=64, randomize=ALL)
    obs0, info0 = plain.reset(seed=5, options={"task": "rag_on_hand"})
    obs1, info1 = varied.reset(seed=5, options={"task": "rag_on_hand"})
    for name, pose in info0["object_poses"].items():
        assert np.allclose(pose, info1["object_poses"][name])  # the same layout: paired comparisons hold
    assert np.abs(obs0["images"]["front"].astype(int) - obs1["images"]["front"]).mean() > 2
    c0, c1 = info0["calibration"]["front"], info1["calibration"]["front"]
    # camera centre in the world: -R^T t; it moved by the drawn shift
    centre = [-np.asarray(c["R"]).T @ np.asarray(c["t"]) for c in (c0, c1)]
    assert np.allclose(centre[1] - centre[0], info1["scene_variation"]["camera_shift_m"], atol=1e-6)
    turn = np.arccos(np.clip((np.trace(np.asarray(c0["R"]) @ np.asarray(c1["R"]).T) - 1) / 2, -1, 1))
    assert turn == pytest.approx(info1["scene_variation"]["camera_turn"][3], abs=1e-5)
    obs2, _ = plain.reset(seed=5, options={"task": "rag_on_hand"})  # the cached model is untouched
    assert np.array_equal(obs0["images"]["front"], obs2["images"]["front"])
    plain.close()
    varied.close()


def test_eval_records_the_variation_per_trial():
    from intentionvla.eval.runner import evaluate

    results = evaluate("expert", "hri-static", 2, randomize="lighting,camera", progress=False)
    assert results["config"]["randomize"] == ["lighting", "camera"]
    records = results["trials"]
    assert all(set(r["scene_variation"]) == {"light_dir", "light_scale", "camera_shift_m", "camera_turn"}
               for r in records)
    assert records[0]["scene_variation"] != records[1]["scene_variation"]
    plain = evaluate("expert", "hri-static", 2, progress=False)
    assert "scene_variation" not in plain["trials"][0] and plain["config"]["randomize"] == []
