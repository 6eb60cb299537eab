import mujoco
import numpy as np
import pytest

from intentionvla.core.projection import project_points
from intentionvla.sim.env import NUM_OBJECTS, IntentionSimEnv
from intentionvla.sim.objects import footprint_corners, get_object, polygons_overlap
from intentionvla.sim.rotations import quat_yaw


def _run(env, seed, steps=6):
    obs, info = env.reset(seed=seed, options={"task": "marker_on_hand"})
    frames, states = [obs["images"]["front"]], [obs["state"]]
    actions = np.tile([0.01, -0.01, -0.01, 0.0, 0.0, 0.05, 0.5], (steps, 1))
    for a in actions:
        obs, *_ = env.step(a)
        frames.append(obs["images"]["front"])
        states.append(obs["state"])
    return np.stack(frames), np.stack(states), info


def test_same_seed_same_episode_bit_for_bit():
    a, b = IntentionSimEnv(image_size=48), IntentionSimEnv(image_size=48)
    fa, sa, ia = _run(a, seed=11)
    fb, sb, ib = _run(b, seed=11)
    assert np.array_equal(fa, fb) and np.array_equal(sa, sb)
    assert ia["object_names"] == ib["object_names"]
    _, sc, ic = _run(a, seed=12)
    assert not np.array_equal(sa, sc) or ia["object_names"] != ic["object_names"]
    fa2, sa2, _ = _run(a, seed=11)  # a reused env replays the episode exactly too
    assert np.array_equal(fa, fa2) and np.array_equal(sa, sa2)
    a.close()
    b.close()


def test_observation_and_info_contract(small_env):
    obs, info = small_env.reset(seed=4, options={"task": "phone_on_charger", "instruction": "My phone is out of battery."})
    assert obs["images"]["front"].shape == (64, 64, 3) and obs["images"]["front"].dtype == np.uint8
    assert obs["state"].shape == (7,) and obs["state"].dtype == np.float32
    assert obs["joints"].shape == (8,) and obs["joints"].dtype == np.float32
    assert info["instruction_kind"] == "intention" and info["task"] == "phone_on_charger"
    assert len(info["object_names"]) == NUM_OBJECTS == len(set(info["object_names"]))
    assert info["object_names"][:2] == ["phone", "charger"]
    assert set(info["object_poses"]) == set(info["object_names"]) == set(info["gt_boxes"])
    calib = info["calibration"]["front"]
    assert np.asarray(calib["K"]).shape == (3, 3) and calib["width"] == 64
    assert not info["success"] and not info["grasped"]
    assert small_env.observation_space["state"].contains(obs["state"])
    # the five objects lie on the table without overlapping
    corners = [footprint_corners(get_object(n), p[0], p[1], quat_yaw(p[3:]))
               for n, p in info["object_poses"].items()]
    assert all(not polygons_overlap(corners[i], corners[j]) for i in range(5) for j in range(i + 1, 5))
    assert all(abs(p[2]) < 0.01 for p in info["object_poses"].values())


def test_unseen_and_direct_kinds(small_env):
    _, info = small_env.reset(seed=0, options={"task": "phone_on_hand"})
    assert info["instruction"] == "Put the phone on the hand." and info["instruction_kind"] == "direct"
    _, info = small_env.reset(seed=0, options={"task": "phone_on_hand", "instruction": "I want to hear my sister's voice."})
    assert info["instruction_kind"] == "unseen"


def test_gt_boxes_contain_projected_object_centres(small_env):
    _, info = small_env.reset(seed=5, options={"task": "rag_on_hand"})
    calib = info["calibration"]["front"]
    for name, pose in info["object_poses"].items():
        spec = get_object(name)
        uv, vis = project_points(calib, (pose[:3] + [0, 0, spec.box_half[2]])[None])
        box = info["gt_boxes"][name]
        if vis[0] and np.all(np.isfinite(box)):
            assert box[0] - 1 <= uv[0, 0] <= box[2] + 1 and box[1] - 1 <= uv[0, 1] <= box[3] + 1, name


def test_ee_projection_matches_segmentation_centroid():
    env = IntentionSimEnv(image_size=160)
    env.reset(seed=2, options={"task": "phone_on_hand"})
    for _ in range(3):
        obs, *_ = env.step(np.array([0.02, 0.01, -0.01, 0, 0, 0, 1.0]))
    calib = env.calibration()["front"]
    uv, in_view = project_points(calib, obs["state"][None, :3].astype(np.float64))
    assert in_view[0]
    # render only the gripper site (a 1 cm sphere in group 5), unoccluded
    option = mujoco.MjvOption()
    option.geomgroup[:] = 0
    option.sitegroup[:] = 0
    option.sitegroup[5] = 1
    with mujoco.Renderer(env.model, 160, 160) as renderer:
        renderer.enable_segmentation_rendering()
        renderer.update_scene(env.data, "front", scene_option=option)
        seg = renderer.render()
    ys, xs = np.nonzero((seg[..., 1] == int(mujoco.mjtObj.mjOBJ_SITE)) & (seg[..., 0] == env.model.site("gripper").id))
    assert xs.size > 3
    centroid = np.array([xs.mean() + 0.5, ys.mean() + 0.5])  # pixel centres
    assert np.linalg.norm(centroid - uv[0]) < 1.0
    env.close()


def test_depth_and_wrist_camera():
    env = IntentionSimEnv(cameras=("front", "wrist"), image_size=32, depth=True)
    obs, info = env.reset(seed=0, options={"task": "phone_on_hand"})
    assert set(obs["images"]) == {"front", "wrist"} and set(info["calibration"]) == {"front", "wrist"}
    depth = obs["depth"]["front"]
    assert depth.shape == (32, 32) and depth.dtype == np.float32 and 0.2 < np.median(depth) < 3.0
    env.close()


@pytest.mark.parametrize("action, match", [
    (np.zeros(6), r"shape \(7,\)"),
    (np.zeros((1, 7)), r"shape \(7,\)"),
    (np.array([0, 0, np.nan, 0, 0, 0, 1]), r"non-finite values at indices \[2\]"),
    (np.array([0, 0, 0, 0, np.inf, 0, 1]), r"indices \[4\]"),
])
def test_bad_actions_are_rejected(small_env, action, match):
    small_env.reset(seed=0, options={"task": "phone_on_hand"})
    with pytest.raises(ValueError, match=match):
        small_env.step(action)


def test_bad_reset_options(small_env):
    with pytest.raises(ValueError, match="unknown task 'phone_on_moon'.*phone_on_hand"):
        small_env.reset(seed=0, options={"task": "phone_on_moon"})
    with pytest.raises(ValueError, match="options=\\{'task'"):
        small_env.reset(seed=0)
    with pytest.raises(ValueError, match="unknown cameras"):
        IntentionSimEnv(cameras=("top",))


def test_an_object_appearance_keeps_its_name_and_surface_and_has_its_own_footprint():
    hand = get_object("hand")
    assert hand.num_appearances >= 3 and hand.appearance(0) is hand
    other = hand.appearance(2)  # the one with a sleeved forearm: it reaches further back
    assert (other.name, other.surface, other.body) == (hand.name, hand.surface, hand.body)
    assert other.geoms != hand.geoms and other.box_half[0] > hand.box_half[0]
    with pytest.raises(ValueError, match="appearances 0..4, got 5"):
        hand.appearance(hand.num_appearances)
    assert get_object("phone").num_appearances == 1


def test_varied_appearances_draw_the_hand_per_seed_and_fixed_keeps_the_first():
    fixed, varied = IntentionSimEnv(image_size=64), IntentionSimEnv(image_size=64, appearances="varied")
    picks = {}
    for seed in range(12):
        _, info = varied.reset(seed=seed, options={"task": "phone_on_hand"})
        picks[seed] = info["appearances"][1]  # the placement: the hand
        assert info["object_names"][1] == "hand" and info["appearances"][0] == 0  # the phone has one
    assert len(set(picks.values())) >= 3
    _, again = varied.reset(seed=5, options={"task": "phone_on_hand"})
    assert again["appearances"][1] == picks[5]  # the seed decides it
    seed = next(s for s, k in picks.items() if k != 0)
    obs_v, info_v = varied.reset(seed=seed, options={"task": "phone_on_hand"})
    obs_f, info_f = fixed.reset(seed=seed, options={"task": "phone_on_hand"})
    assert info_f["appearances"] == [0] * NUM_OBJECTS
    assert not np.array_equal(obs_v["images"]["front"], obs_f["images"]["front"])
    with pytest.raises(ValueError, match="appearances must be one of"):
        IntentionSimEnv(appearances="random")
    fixed.close()
    varied.close()
