import numpy as np
import pytest

from intentionvla.sim.env import IntentionSimEnv
from intentionvla.sim.expert import run_expert_episode
from intentionvla.sim.tasks import list_tasks


@pytest.fixture(scope="module")
def blind_env():
    env = IntentionSimEnv(cameras=())
    yield env
    env.close()


@pytest.mark.parametrize("task", list_tasks())
def test_expert_solves_every_task(blind_env, task):
    for seed in (0, 1):
        rollout = run_expert_episode(blind_env, task, seed=seed, record=False)
        assert rollout.success, f"{task} seed {seed} failed after {rollout.num_steps} steps"
        assert rollout.num_steps < blind_env.task.time_limit


def test_rollout_arrays_line_up(small_env):
    rollout = run_expert_episode(small_env, "rag_on_plate", "I need to clean the dish.", seed=3)
    T = rollout.num_steps
    assert rollout.success and rollout.instruction_kind == "unseen"
    assert rollout.images["front"].shape == (T, 64, 64, 3)
    assert rollout.states.shape == (T, 7) and rollout.joints.shape == (T, 8) and rollout.actions.shape == (T, 7)
    assert rollout.gt_boxes.shape == (T, 5, 4) and rollout.object_poses.shape == (T, 5, 7)
    assert rollout.grasped.any() and not rollout.grasped[0]
    # the state change follows the commanded deltas (what a policy must learn)
    moved = rollout.states[1:, :3] - rollout.states[:-1, :3]
    err = np.abs(moved - rollout.actions[:-1, :3]).mean()
    assert err < 0.004


def test_expert_demos_differ_across_seeds(blind_env):
    # different layouts (and, with variation "random", different motion parameters)
    a = run_expert_episode(blind_env, "phone_on_hand", seed=0, record=False)
    b = run_expert_episode(blind_env, "phone_on_hand", seed=1, record=False, variation="random")
    assert a.num_steps != b.num_steps or not np.allclose(a.actions, b.actions)


def test_default_expert_has_no_hidden_per_episode_variation(blind_env):
    """variation "none": the motion parameters are the same in every episode, so the action
    is a function of the observation; "random" keeps version 1's per-episode draws."""
    from intentionvla.sim.expert import ExpertParams, ScriptedExpert

    blind_env.reset(seed=0, options={"task": "phone_on_hand"})
    params = []
    for seed in (0, 1):
        expert = ScriptedExpert()
        expert.reset(blind_env.task, np.random.default_rng(seed))
        params.append(expert.params)
    assert params[0] == params[1] == ExpertParams.nominal()
    drawn = []
    for seed in (0, 1):
        expert = ScriptedExpert(variation="random")
        expert.reset(blind_env.task, np.random.default_rng(seed))
        drawn.append(expert.params)
    assert drawn[0] != drawn[1]
    with pytest.raises(ValueError, match="variation"):
        ScriptedExpert(variation="sometimes")


@pytest.mark.parametrize("task", ["phone_on_hand", "pencilbox_on_hand", "phone_on_charger"])
def test_expert_yaw_never_wraps_and_wrist_stays_level(blind_env, task):
    """The state's yaw stays within +-MAX_SITE_YAW (+ tolerance), far from the +-pi wrap, and
    the commanded roll/pitch deltas are exactly zero (the command is level from the start)."""
    from intentionvla.sim.expert import MAX_SITE_YAW

    for seed in range(3):
        rollout = run_expert_episode(blind_env, task, seed=seed, record=False)
        assert rollout.success
        assert np.abs(rollout.states[:, 5]).max() < MAX_SITE_YAW + 0.1 < np.pi - 0.4
        assert np.abs(rollout.actions[:, 3:5]).max() < 1e-6


def test_gripper_yaw_follows_the_way_the_gripper_already_turns():
    """An object at ~90 degrees can be taken turning either way; the expert's answer
    depends on the gripper's current yaw (observed), so a policy that has started one way
    is told to go on, not to swing back a half turn. It never leaves +-MAX_SITE_YAW."""
    from intentionvla.sim.expert import MAX_SITE_YAW, _gripper_yaw

    near_90 = np.pi / 2 + 0.05
    assert _gripper_yaw(near_90, 0.3) == pytest.approx(near_90)
    assert _gripper_yaw(near_90, -0.3) == pytest.approx(near_90 - np.pi)
    assert _gripper_yaw(near_90 + np.pi, 0.3) == pytest.approx(near_90)  # mod pi
    for current in np.linspace(-MAX_SITE_YAW, MAX_SITE_YAW, 25):
        for angle in np.linspace(-np.pi, np.pi, 25):
            assert abs(_gripper_yaw(angle, current)) <= MAX_SITE_YAW + 1e-9
