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
    a = run_expert_episode(blind_env, "phone_on_hand", seed=0, record=False)
    b = run_expert_episode(blind_env, "phone_on_hand", seed=1, record=False)
    assert a.num_steps != b.num_steps or not np.allclose(a.actions, b.actions)
