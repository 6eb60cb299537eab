"""The diagnostic ladder's rungs 0 (privileged state) and 1 (frozen vision) end to end on tiny recordings."""
import dataclasses
import json

import numpy as np
import pytest
import torch

from intentionvla.eval.policy import checkpoint_steps_per_chunk
from intentionvla.eval.runner import observation_for
from intentionvla.ladder.conditions import ENV_STATE_NAMES, check_rungs, privileged_condition, privileged_names
from intentionvla.ladder.rung import RungPolicy, load_rung
from intentionvla.ladder.run import IMAGE_CACHE, LadderConfig, load_rung_data, run_ladder
from intentionvla.sim.record import record_dataset
from intentionvla.sim.tasks import suite_tasks
from intentionvla.train.recipe import RECIPES

TASKS = suite_tasks("id-direct")



@pytest.fixture(scope="module")
def blind_dataset(tmp_path_factory):
    """One expert episode per in-distribution task, no camera (rung 0 reads no pixels)."""
    root = tmp_path_factory.mktemp("ladder") / "dataset"
    summary = record_dataset("train", 1, root, seed=0, cameras=(), tasks=TASKS)
    assert summary["episodes"] == len(TASKS)
    return root


def test_privileged_condition_layout():
    tasks = ["a", "b"]
    state = np.arange(7, dtype=np.float32)
    env = np.arange(10, dtype=np.float32) + 100
    cond = privileged_condition(state, env, "b", tasks)
    names = privileged_names(tasks)
    assert cond.shape == (len(names),) == (10 + 7 + 3 + 3 + 2 + 2,)
    np.testing.assert_allclose(cond[names.index("target_rel.x"):][:3], env[:3] - state[:3])
    np.testing.assert_allclose(cond[names.index("placement_rel.x"):][:3], env[5:8] - state[:3])
    # the turns, mod pi: target at yaw 1.2 (stored as cos/sin of twice the yaw), gripper at
    # -1.5 -> 2.7 rad is the same grasp as 2.7 - pi; placement at -0.3 -> -1.5 from the target
    env_yaw = env.copy()
    env_yaw[3:5] = np.cos(2 * 1.2), np.sin(2 * 1.2)
    env_yaw[8:10] = np.cos(2 * -0.3), np.sin(2 * -0.3)
    state_yaw = state.copy()
    state_yaw[5] = -1.5
    turned = privileged_condition(state_yaw, env_yaw, "a", tasks)
    assert turned[names.index("target_rel.yaw")] == pytest.approx(2.7 - np.pi, abs=1e-5)
    assert turned[names.index("placement_to_target.yaw")] == pytest.approx(-1.5, abs=1e-5)
    assert cond[-2:].tolist() == [0.0, 1.0]
    batch = privileged_condition(np.stack([state] * 3), np.stack([env] * 3), ["a", "b", "a"], tasks)
    assert batch.shape == (3, len(names)) and batch[:, -2].tolist() == [1.0, 0.0, 1.0]
    with pytest.raises(ValueError, match="not among the rung's training tasks"):
        privileged_condition(state, env, "c", tasks)
    with pytest.raises(ValueError, match="unknown rung"):
        check_rungs("privileged,telepathy")
    with pytest.raises(ValueError, match="needs the environment state"):
        privileged_condition(state, env[:9], "a", tasks)


def test_the_simulator_records_the_pose_layout_the_policy_reads():
    """sim.env writes observation.environment_state; model.object_poses reads it (two modules
    that must not import each other until the shared schema package exists: issue 13)."""
    from intentionvla.model.object_poses import ENV_STATE_NAMES as read
    from intentionvla.sim.env import ENVIRONMENT_STATE_NAMES as written

    assert tuple(written) == read == ENV_STATE_NAMES


def test_recording_stores_true_poses_and_its_versions(blind_dataset):
    info = json.loads((blind_dataset / "meta" / "info.json").read_text())
    assert info["features"]["observation.environment_state"]["names"] == list(ENV_STATE_NAMES)
    assert info["source"]["sim_version"] == 2 and info["source"]["expert"]["variation"] == "none"
    data = load_rung_data("privileged", blind_dataset, horizon=16)
    assert data.conditions.shape[0] == data.chunks.shape[0] and data.chunks.shape[1:] == (16, 7)
    assert data.tasks == sorted(TASKS) and np.isfinite(data.conditions).all()
    # a resumed recording must come from the same expert: mixing variations is refused
    with pytest.raises(ValueError, match="made by"):
        record_dataset("train", 1, blind_dataset, seed=0, cameras=(), tasks=TASKS, variation="random")


def test_a_dataset_without_true_poses_gets_a_clear_error(tmp_path):
    from intentionvla.core.schema import ROBOT_FEATURES
    from intentionvla.data.lerobot_v3 import LeRobotV3Writer

    frames = {k: np.zeros((3, *spec.shape), dtype=spec.dtype) for k, spec in ROBOT_FEATURES.items()}
    meta = {"task_id": "phone_on_hand", "instruction": "x", "instruction_kind": "direct",
            "target_object": "phone", "placement_object": "hand", "object_names": ["phone", "hand"],
            "calibration": {}, "seed": 0}
    with LeRobotV3Writer(tmp_path / "ds", cameras=()) as writer:
        writer.add_episode(frames, {}, meta)
        writer.finalize()
    with pytest.raises(ValueError, match="observation.environment_state"):
        load_rung_data("privileged", tmp_path / "ds", horizon=16)


def test_ladder_trains_evaluates_and_resumes(blind_dataset, tmp_path):
    cfg = LadderConfig(out=str(tmp_path / "ladder"), dataset=str(blind_dataset), steps=4, batch_size=8,
                       warmup_steps=0, trials=1, suites=["id-direct"], workers=1, progress=False,
                       action_space="delta", ddim_init_noise=1.0, json=str(tmp_path / "ladder.json"))
    report = run_ladder(cfg)
    rung = report["rungs"]["privileged"]
    assert rung["trials"] == len(TASKS) and 0.0 <= rung["success_rate"] <= 1.0
    assert set(rung) >= {"success_rate", "grasp_rate", "closest_approach_m", "trials", "train_s"}
    assert json.loads((tmp_path / "ladder.json").read_text())["rungs"]["privileged"] == rung
    again = run_ladder(cfg)  # finished: re-read, not retrained or re-rolled
    assert again["rungs"]["privileged"] == rung

    # the checkpoint round-trips, and the executed gripper is a clean open/close command
    ckpt = tmp_path / "ladder" / "privileged"
    model, normalizer, _ = load_rung(ckpt)
    policy = RungPolicy(ckpt)
    cond = torch.randn(1, len(model.config.condition_names))
    a = model.sample(cond, generator=torch.Generator().manual_seed(0))
    b = policy.model.sample(cond, generator=torch.Generator().manual_seed(0))
    torch.testing.assert_close(a, b)
    from intentionvla.sim.env import IntentionSimEnv

    env = IntentionSimEnv(cameras=())
    obs, info = env.reset(seed=0, options={"task": TASKS[0]})
    policy.reset(0)
    chunk = policy.infer(observation_for(policy, obs, info, info["instruction"]))
    env.close()
    assert chunk["actions"].shape == (16, 7) and set(np.unique(chunk["actions"][:, 6])) <= {0.0, 1.0}

    # rung 0 with a localizer's error: the true poses plus noise drawn from the call's seed
    truth = np.asarray(info["environment_state"], dtype=np.float64)
    assert np.array_equal(policy.perturbed(truth), truth)  # no noise asked: the true poses
    noisy = RungPolicy(ckpt, pose_noise=0.02, yaw_noise=0.1)
    seen = []
    for _ in range(2):
        noisy.reset(5)
        noisy.infer(observation_for(noisy, obs, info, info["instruction"]))
        seen.append(noisy.perturbed(truth))  # the generator the call left, replayed from its seed
    np.testing.assert_array_equal(seen[0], seen[1])
    policy.reset(5)
    clean = policy.infer(observation_for(policy, obs, info, info["instruction"]))["actions"]
    noisy.reset(5)
    assert not np.allclose(noisy.infer(observation_for(noisy, obs, info, info["instruction"]))["actions"], clean)
    moved = np.abs(seen[0] - truth)
    assert 1e-4 < moved[[0, 1, 2, 5, 6, 7]].max() < 0.2
    np.testing.assert_allclose(np.hypot(seen[0][[3, 8]], seen[0][[4, 9]]), 1.0, atol=1e-9)  # still unit angles
    with pytest.raises(ValueError, match="pose_noise"):
        RungPolicy(ckpt, pose_noise=-0.01)


def test_noise_injected_demonstrations_keep_the_experts_labels(tmp_path):
    """DART: the executed deltas carry noise (states leave the expert's path), the labels
    stay the expert's commands within the arm's limits, and the source says so."""
    from intentionvla.data.lerobot_v3 import LeRobotV3Dataset
    from intentionvla.sim.env import ACTION_HIGH, ACTION_LOW

    gaps = {}
    for noise in (0.0, 0.005):
        root = tmp_path / f"noise-{noise}"
        record_dataset("train", 1, root, seed=3, cameras=(), tasks=["rag_on_hand"], action_noise=noise)
        ds = LeRobotV3Dataset(root)
        assert ds.info["source"]["expert"].get("action_noise", 0.0) == noise
        frames = ds.episode_frames(0)
        actions, states = frames["action"], frames["observation.state"]
        assert (actions >= ACTION_LOW - 1e-6).all() and (actions <= ACTION_HIGH + 1e-6).all()
        gaps[noise] = np.abs(states[1:, :3] - states[:-1, :3] - actions[:-1, :3]).mean()
    assert gaps[0.005] > 2 * gaps[0.0]
    with pytest.raises(ValueError, match="action_noise"):
        record_dataset("train", 1, tmp_path / "bad", cameras=(), tasks=["rag_on_hand"], action_noise=float("nan"))



def test_a_recording_with_varied_appearances_says_so_and_its_seeds_replay_them(tmp_path):
    from intentionvla.data.lerobot_v3 import LeRobotV3Dataset
    from intentionvla.sim.env import IntentionSimEnv

    record_dataset("train", 2, tmp_path / "varied", seed=0, cameras=(), tasks=["rag_on_hand"], appearances="varied")
    ds = LeRobotV3Dataset(tmp_path / "varied")
    assert ds.info["source"]["appearances"] == "varied"
    env = IntentionSimEnv(cameras=(), appearances="varied")
    meta = ds.episode_meta(0)
    _, info = env.reset(seed=meta["seed"], options={"task": meta["task_id"], "instruction": meta["instruction"]})
    assert info["object_names"] == list(meta["object_names"])  # the episode's scene, appearance included
    record_dataset("train", 1, tmp_path / "fixed", seed=0, cameras=(), tasks=["rag_on_hand"])
    assert "appearances" not in LeRobotV3Dataset(tmp_path / "fixed").info["source"]
    with pytest.raises(ValueError, match="appearances must be one of"):
        record_dataset("train", 1, tmp_path / "bad", cameras=(), tasks=["rag_on_hand"], appearances="many")


def test_a_relative_action_space_rung_returns_world_targets(blind_dataset, tmp_path):
    """--action-space relative: chunks are trained per chunk position and come back as
    world-frame position targets near the gripper, which the harness executes."""
    cfg = LadderConfig(out=str(tmp_path / "rel"), dataset=str(blind_dataset), steps=2, batch_size=8,
                       warmup_steps=0, trials=1, suites=["id-direct"], workers=1, progress=False,
                       action_space="relative")
    report = run_ladder(cfg)
    assert report["rungs"]["privileged"]["trials"] == len(TASKS)
    policy = RungPolicy(tmp_path / "rel" / "privileged")
    assert policy.model.config.expert.action_space == "relative"
    assert policy.normalizer.stats["action"].shape == (16, 7)  # one scale per chunk position
    from intentionvla.sim.env import IntentionSimEnv

    env = IntentionSimEnv(cameras=())
    obs, info = env.reset(seed=0, options={"task": TASKS[0]})
    policy.reset(0)
    chunk = policy.infer(observation_for(policy, obs, info, info["instruction"]))
    env.close()
    assert chunk["actions"].shape == (16, 7) and chunk["targets"].shape == (16, 3)
    reached = obs["state"][:3] + np.cumsum(chunk["actions"][:, :3], axis=0)  # the open-loop deltas reach them
    np.testing.assert_allclose(reached, chunk["targets"], atol=1e-5)


@pytest.fixture(scope="module")
def camera_dataset(tmp_path_factory):
    """One expert episode per in-distribution task, front camera at 64 px (2 x 2 image tokens)."""
    root = tmp_path_factory.mktemp("ladder-vision") / "dataset"
    record_dataset("train", 1, root, seed=0, cameras=("front",), image_size=64, tasks=TASKS)
    return root


def test_the_vision_rung_reads_cached_frozen_features_and_acts(camera_dataset, tmp_path):
    """The final block's tokens are cached once per frame and read by the rung's localizer."""
    from intentionvla.data.lerobot_v3 import LeRobotV3Dataset
    from intentionvla.ladder.vision import FINAL_LAYER, cached_image_tokens, image_tokens
    from intentionvla.model.vision import pretrained_mobilenet_v2
    from intentionvla.sim.env import IntentionSimEnv

    cfg = LadderConfig(out=str(tmp_path / "ladder"), dataset=str(camera_dataset), rungs=["vision"], steps=2,
                       batch_size=8, warmup_steps=0, trials=1, suites=["id-direct"], workers=1, progress=False,
                       vision_layer=FINAL_LAYER)
    report = run_ladder(cfg)
    assert report["rungs"]["vision"]["trials"] == len(TASKS)
    # the cache holds the frozen encoder's tokens of every frame, in dataset order
    cache = tmp_path / "ladder" / IMAGE_CACHE
    tokens = cached_image_tokens(camera_dataset, cache)
    ds = LeRobotV3Dataset(camera_dataset)
    assert tokens.shape == (ds.num_frames, 4, 1280) and tokens.dtype == torch.float16
    direct = image_tokens(pretrained_mobilenet_v2(), ds.episode_video(0, "front")[:2])
    torch.testing.assert_close(tokens[:2].float(), direct, atol=2e-2, rtol=1e-2)
    stamp = cache.stat().st_mtime_ns
    cached_image_tokens(camera_dataset, cache)
    assert cache.stat().st_mtime_ns == stamp  # a matching fingerprint is read, not recomputed

    policy = RungPolicy(tmp_path / "ladder" / "vision")
    assert policy.model.config.image_tokens == 4 and policy.model.config.image_size == 64
    assert policy.model.config.condition_names == privileged_names(policy.model.config.tasks)
    assert policy.model.config.localizes and not policy.model.config.refined  # refined only on block 6
    env = IntentionSimEnv(cameras=("front",), image_size=64)
    obs, info = env.reset(seed=0, options={"task": TASKS[0]})
    policy.reset(0)
    assert policy.camera == "front"
    chunk = policy.infer(observation_for(policy, obs, info, info["instruction"]))
    with pytest.raises(ValueError, match="reads camera 'front'"):
        policy.infer({**observation_for(policy, obs, info, info["instruction"]), "image": None})
    env.close()
    assert "targets" in chunk and chunk["actions"].shape == (16, 7) and np.isfinite(chunk["actions"]).all()


def test_the_full_rung_runs_the_real_pipeline(camera_dataset, tmp_path):
    """Rung 2 annotates the dataset, trains stages 1 and 2 of the real policy, and is
    evaluated by the same harness; a re-run only re-reads it."""
    import shutil

    dataset = tmp_path / "dataset"
    shutil.copytree(camera_dataset, dataset)  # annotation writes into the dataset
    recipe = dataclasses.replace(RECIPES["tiny"], stage1_batch_size=2)  # rung 2 trains a named recipe
    cfg = LadderConfig(out=str(tmp_path / "ladder"), dataset=str(dataset), rungs=["full"], config="tiny",
                       recipe=recipe, trials=1, suites=["id-direct"], workers=1, progress=False)
    report = run_ladder(cfg)
    rung = report["rungs"]["full"]
    assert rung["trials"] == len(TASKS) and rung["train_steps"] == 2
    assert (dataset / "annotations" / "reasoning.parquet").is_file()
    assert (tmp_path / "ladder" / "full-stage1" / "config.json").is_file()
    assert rung["train_s"] > 0
    assert checkpoint_steps_per_chunk(tmp_path / "ladder" / "full") == 8  # the recipe's, for eval and serve
    assert run_ladder(cfg)["rungs"]["full"]["success_rate"] == rung["success_rate"]
    # a baseline runs the same recipe: --policy-type reaches both stages (pi0: its own
    # expert on the cached prefix, then the same evaluation harness)
    baseline = dataclasses.replace(cfg, out=str(tmp_path / "baseline"), policy_type="pi0")
    assert run_ladder(baseline)["rungs"]["full"]["trials"] == len(TASKS)
    saved = json.loads((tmp_path / "baseline" / "full" / "config.json").read_text())
    assert saved["policy"]["policy_type"] == "pi0"
    assert (tmp_path / "baseline" / "full" / "feature_cache" / "cache.json").is_file()
    with pytest.raises(ValueError, match="--policy-type must be one of"):
        dataclasses.replace(cfg, policy_type="pi1").validate()


def test_the_localizer_learns_where_objects_are_from_a_feature_map():
    """On synthetic 8 x 8 maps where one channel marks the target's cell and another the
    placement's, the localizer's keypoints find held-out positions (and an untrained one does
    not), and their rays put the objects where they are on the table (a camera 1 m above
    it looking down: x = u, y = -v in [-1, 1] units)."""
    from intentionvla.model.object_poses.localizer import ObjectLocalizer

    torch.manual_seed(0)
    grid, tasks = 8, 2

    def batch(n):
        cells = torch.randint(grid * grid, (n, 2))  # target, placement
        image = torch.zeros(n, grid * grid, 4)
        image[torch.arange(n), cells[:, 0], 0] = 1.0
        image[torch.arange(n), cells[:, 1], 1] = 1.0
        centers = (torch.stack([cells % grid, cells // grid], -1).float() + 0.5) / grid * 2 - 1  # (n, 2, 2) u, v
        env = torch.zeros(n, len(ENV_STATE_NAMES))  # heights 0
        env[:, 0:2], env[:, 5:7] = centers[:, 0] * torch.tensor([1.0, -1.0]), centers[:, 1] * torch.tensor([1.0, -1.0])
        return image, torch.zeros(n, 7), torch.eye(tasks)[torch.randint(tasks, (n,))], env, centers

    localizer = ObjectLocalizer(grid * grid, 4, tasks, width=16, hidden=32)
    image, state, task, env, centers = batch(512)
    localizer.set_statistics(state.numpy(), env.numpy())
    localizer.set_camera({"K": [[4.0, 0, 4], [0, 4.0, 4], [0, 0, 1]], "R": np.diag([1.0, -1, -1]).tolist(),
                          "t": [0.0, 0.0, 1.0], "width": grid, "height": grid})
    test = batch(256)
    untrained = (localizer(*test[:3]).keypoints - test[4]).abs().mean()
    opt = torch.optim.Adam(localizer.parameters(), 3e-3)
    for _ in range(150):
        loss = localizer.loss(image, state, task, env, centers)
        opt.zero_grad()
        loss.backward()
        opt.step()
    error = (localizer(*test[:3]).keypoints - test[4]).abs().mean()
    # within a tenth of a cell (2 / 8 wide), from about a quarter of the image; cell centres
    # at linspace(-1, 1) instead of the labels' (i + 0.5) / 8 left 0.05 here
    assert error < 0.025 < 0.1 < untrained
    assert (localizer.predict(*test[:3])[:, [0, 1, 5, 6]] - test[3][:, [0, 1, 5, 6]]).abs().mean() < 0.025


def test_a_fine_map_refines_the_localizers_keypoints_within_a_cell():
    """Synthetic maps: the coarse 8 x 8 tokens mark the cell holding each object, a 16 x 16 fine
    map (folded 2 x 2 into the tokens' channels, as model.object_poses.localizer.pose_maps does) marks
    where inside it. Refined in the fine map, the keypoints find the fine cell; a coarse-only
    localizer on the same tokens cannot (it is a quarter of a coarse cell off on average)."""
    from intentionvla.model.object_poses.localizer import ObjectLocalizer, pack_maps

    torch.manual_seed(0)
    grid, fine_grid, tasks = 8, 16, 2

    def batch(n):
        cells = torch.randint(fine_grid * fine_grid, (n, 2))  # fine cells: target, placement
        u, v = cells % fine_grid, cells // fine_grid
        fine = torch.zeros(n, 2, fine_grid, fine_grid)
        coarse = torch.zeros(n, 2, grid, grid)
        for k in range(2):
            fine[torch.arange(n), k, v[:, k], u[:, k]] = 1.0
            coarse[torch.arange(n), k, v[:, k] // 2, u[:, k] // 2] = 1.0
        tokens = pack_maps(coarse, fine)  # (n, 64, 10)
        centers = (torch.stack([u, v], -1).float() + 0.5) / fine_grid * 2 - 1  # (n, 2, 2)
        env = torch.zeros(n, len(ENV_STATE_NAMES))
        env[:, 0:2], env[:, 5:7] = centers[:, 0] * torch.tensor([1.0, -1.0]), centers[:, 1] * torch.tensor([1.0, -1.0])
        return tokens, torch.zeros(n, 7), torch.eye(tasks)[torch.randint(tasks, (n,))], env, centers

    train, test = batch(512), batch(256)
    errors = {}
    for fine_channels in (0, 2):
        localizer = ObjectLocalizer(grid * grid, 10, tasks, width=16, hidden=32, fine_channels=fine_channels,
                                    window=4)
        localizer.set_statistics(train[1].numpy(), train[3].numpy())
        localizer.set_camera({"K": [[8.0, 0, 8], [0, 8.0, 8], [0, 0, 1]], "R": np.diag([1.0, -1, -1]).tolist(),
                              "t": [0.0, 0.0, 1.0], "width": fine_grid, "height": fine_grid})
        opt = torch.optim.Adam(localizer.parameters(), 3e-3)
        for _ in range(200):
            loss = localizer.loss(*train[:3], train[3], train[4])
            opt.zero_grad()
            loss.backward()
            opt.step()
        with torch.no_grad():
            errors[fine_channels] = float((localizer(*test[:3]).keypoints - test[4]).abs().mean())
    assert errors[2] < 0.02 < 0.04 < errors[0], errors  # a fine cell is 0.125 wide, a coarse one 0.25


def test_the_localizers_labels_are_where_the_camera_sees_the_objects():
    from intentionvla.model.object_poses import image_positions
    from intentionvla.sim.env import IntentionSimEnv

    env = IntentionSimEnv(cameras=("front",), image_size=96)
    obs, info = env.reset(seed=3, options={"task": TASKS[0]})
    boxes, pose = env.gt_boxes(), info["environment_state"]
    uv = image_positions(pose[None], env.calibration()["front"])[0]  # (2, 2): target, placement
    env.close()
    for (u, v), name in zip((uv + 1) / 2 * 96, (env.task.target, env.task.placement)):
        x0, y0, x1, y1 = boxes[name]
        assert x0 <= u <= x1 and y0 <= v <= y1, (name, u, v, boxes[name])


def test_a_localizing_vision_rung_estimates_the_poses_rung_0_reads(camera_dataset, tmp_path):
    """--vision-head localizer (the default): the expert reads rung 0's condition, built at test time from
    the poses the localizer estimates from the image (the true poses are never read)."""
    from intentionvla.sim.env import IntentionSimEnv

    cfg = LadderConfig(out=str(tmp_path / "loc"), dataset=str(camera_dataset), rungs=["vision"], steps=2,
                       batch_size=8, warmup_steps=0, trials=1, suites=["id-direct"], workers=1, progress=False)
    assert cfg.vision_layer == 6  # the default: the measured best
    assert run_ladder(cfg)["rungs"]["vision"]["trials"] == len(TASKS)
    policy = RungPolicy(tmp_path / "loc" / "vision")
    config = policy.model.config
    assert config.localizes and config.condition_names == privileged_names(config.tasks)
    assert config.refined and config.image_dim == 128  # block 6 + block 3: the policy's object_poses maps
    env = IntentionSimEnv(cameras=("front",), image_size=64)
    obs, info = env.reset(seed=2, options={"task": TASKS[2]})
    env.close()
    policy.reset(2)
    blind_info = {k: v for k, v in info.items() if k != "environment_state"}
    chunk = policy.infer(observation_for(policy, obs, blind_info, info["instruction"]))
    assert chunk["actions"].shape == (16, 7) and np.isfinite(chunk["actions"]).all()
    from intentionvla.ladder.vision import image_tokens

    image = image_tokens(policy.image_encoder, obs["images"]["front"][None], 6, refined=True)
    estimated = policy.condition(obs, blind_info, image)[:len(ENV_STATE_NAMES)]
    assert not np.allclose(estimated, info["environment_state"], atol=1e-4)  # an estimate, not the truth
    from intentionvla.ladder.run import image_cache_name

    assert (tmp_path / "loc" / image_cache_name(6, refined=True)).is_file() and not (tmp_path / "loc" / IMAGE_CACHE).exists()
    with pytest.raises(ValueError, match="different settings"):  # the block read is part of the run's identity
        run_ladder(LadderConfig(**{**cfg.__dict__, "vision_layer": 18, "steps": 3}))


def test_the_full_rung_with_object_poses_locates_what_its_queries_name(camera_dataset, tmp_path):
    """--object-poses: rung 2's policy carries the grounded-pose head; stage 2 trains it on the
    recorded poses (its statistics and the camera come from the dataset), the checkpoint
    round-trips it, and at inference its pose tokens come from the image alone (a blank image
    gives other tokens), with the engine asking for the robot state."""
    import shutil

    from intentionvla.infer.engine import InferenceEngine
    from intentionvla.model import load_policy
    from intentionvla.sim.env import IntentionSimEnv

    dataset = tmp_path / "dataset"
    shutil.copytree(camera_dataset, dataset)
    recipe = dataclasses.replace(RECIPES["tiny"], stage1_batch_size=2, stage2_steps=3, object_poses=True)
    cfg = LadderConfig(out=str(tmp_path / "ladder"), dataset=str(dataset), rungs=["full"], config="tiny",
                       recipe=recipe, trials=1, suites=["id-direct"], workers=1, progress=False)
    assert run_ladder(cfg)["rungs"]["full"]["trials"] == len(TASKS)
    loaded = load_policy(tmp_path / "ladder" / "full")
    head = loaded.policy.object_poses
    assert loaded.policy.config.pose is not None and head is not None
    from intentionvla.annotate.formats import episode_objects  # what stage 1 read its objects from

    assert list(head.objects) == sorted({n for pair in episode_objects(dataset).values() for n in pair})
    assert loaded.policy.config.pose.objects == list(head.objects)
    assert float(head.condition_std[0]) != 1.0  # set from the recorded poses
    assert not torch.equal(head.localizer.ray_basis, torch.eye(3))  # the dataset's camera
    assert (tmp_path / "ladder" / "full" / "feature_cache" / "pose-maps.safetensors").is_file()

    env = IntentionSimEnv(cameras=("front",), image_size=64)
    obs, info = env.reset(seed=4, options={"task": TASKS[0]})
    env.close()
    engine = InferenceEngine.from_checkpoint(tmp_path / "ladder" / "full")
    with pytest.raises(ValueError, match="uses the robot state"):
        engine.infer(obs["images"]["front"], info["instruction"])
    result = engine.infer(obs["images"]["front"], info["instruction"], obs["state"], seed=0)
    assert result.actions.shape == (16, 7) and np.isfinite(result.actions).all()
    vlm = engine.query_states(obs["images"]["front"], info["instruction"])
    seen = loaded.policy.pose_tokens(obs["images"]["front"][None], obs["state"][None], vlm.prompt_state)
    blank = loaded.policy.pose_tokens(np.zeros_like(obs["images"]["front"])[None], obs["state"][None],
                                      vlm.prompt_state)
    assert seen.shape == (1, loaded.policy.config.num_queries, loaded.policy.config.diffusion_hidden)
    assert not torch.allclose(seen, blank)


def test_the_ladder_cli_refuses_bad_settings_before_any_work(tmp_path, capsys):
    from intentionvla.cli import main

    out = tmp_path / "never"
    assert main(["ladder", "--out", str(out), "--rungs", "privileged,bogus"]) == 2
    assert "unknown rung(s) ['bogus']" in capsys.readouterr().err
    assert main(["ladder", "--out", str(out), "--trials", "0"]) == 2
    assert "--trials must be >= 1" in capsys.readouterr().err
    assert main(["ladder", "--out", str(out), "--vision-head", "eyes"]) == 2
    assert "--vision-head" in capsys.readouterr().err  # gone: rung 1 is read through its localizer only
    assert main(["ladder", "--out", str(out), "--rungs", "full", "--recipe.no-object-poses"]) == 2
    assert "add --object-poses" in capsys.readouterr().err  # sim-best refines its localizer
    assert main(["ladder", "--out", str(out), "--rungs", "full", "--config", "paper", "--recipe.stage2-steps", "0"]) == 2
    assert "--stage2-steps must be >= 1" in capsys.readouterr().err
    assert main(["ladder", "--out", str(out), "--no-such-flag"]) == 2  # the generated parser says why
    assert not out.exists()
