"""Action spaces: per-step deltas (the paper's) and chunk-relative targets."""
import numpy as np
import pytest

from intentionvla.eval.execution import ActionScheduler
from intentionvla.model.action_space import chunk_targets, target_reply, world_targets


def _noisy_reach(steps: int = 30, noise: float = 0.004, seed: int = 0):
    """An expert that steps to a fixed goal (unsaturated), its executed steps perturbed as
    DART does: p_{t+1} = p_t + a_t + n_t. -> actions (T, 7), positions (T, 3), goal (3,)."""
    rng = np.random.default_rng(seed)
    goal = np.array([0.3, -0.1, 0.05])
    p = np.array([0.25, 0.0, 0.15])
    positions, actions = [], []
    for t in range(steps):
        a = np.zeros(7)
        a[:3] = 0.5 * (goal - p)
        a[5] = 0.01 * t  # a yaw change per step
        a[6] = float(t < 20)
        positions.append(p.copy())
        actions.append(a)
        p = p + a[:3] + rng.normal(0, noise, 3)
    return np.array(actions), np.array(positions), goal


def test_delta_chunks_are_the_recorded_steps_padded_with_stillness():
    actions, positions, _ = _noisy_reach()
    chunks = chunk_targets(actions, positions, 16, "delta")
    assert chunks.shape == (30, 16, 7)
    np.testing.assert_allclose(chunks[3], actions[3:19], atol=1e-6)
    tail = chunks[25]  # 5 real steps, then zero motion holding the final gripper command
    np.testing.assert_allclose(tail[:5], actions[25:], atol=1e-6)
    assert (tail[5:, :6] == 0).all() and (tail[5:, 6] == actions[-1, 6]).all()


def test_relative_chunks_replay_to_the_recorded_deltas():
    actions, positions, _ = _noisy_reach()
    chunks = chunk_targets(actions, positions, 16, "relative")
    for t in (0, 7, 20):
        world = world_targets(chunks[t], positions[t])
        reply = target_reply(world, positions[t])  # what a relative policy replies
        scheduler = ActionScheduler()  # executes the targets against the measured position
        scheduler.add_reply(0, {**reply, "reasoning": ""})
        replay = np.stack([scheduler.action(k, positions[t + k]) for k in range(8)])
        np.testing.assert_allclose(replay, actions[t:t + 8], atol=1e-6)
        open_loop = np.cumsum(reply["actions"][:, :3], axis=0) + positions[t]  # tracked exactly, the same targets
        np.testing.assert_allclose(open_loop, world[:, :3], atol=1e-5)


def test_relative_position_targets_do_not_carry_the_injected_noise():
    """Each step aims half way to the goal from where noise left it: the delta chunk's
    later steps answer noise the policy cannot foresee, the relative targets much less."""
    actions, positions, goal = _noisy_reach(noise=0.004)
    clean_actions, clean_positions, _ = _noisy_reach(noise=0.0)
    t = 4
    rel = chunk_targets(actions, positions, 8, "relative")[t, :, :3] + positions[t]  # world targets
    delta = chunk_targets(actions, positions, 8, "delta")[t, :, :3]
    delta_clean = chunk_targets(clean_actions, clean_positions, 8, "delta")[t, :, :3]
    # the world targets of later steps converge on the goal, within the noise of one step
    assert np.abs(rel[4:] - goal).max() < 0.006
    # the later deltas are dominated by the answers to noise, not by the motion
    assert np.abs(delta[4:] - delta_clean[4:]).mean() > 2 * np.abs(delta_clean[4:]).mean()


def test_relative_chunk_past_the_end_holds_the_last_target():
    actions, positions, _ = _noisy_reach()
    chunk = chunk_targets(actions, positions, 16, "relative")[27]
    last_target = positions[-1] + actions[-1, :3] - positions[27]
    np.testing.assert_allclose(chunk[3:, :3], np.repeat(last_target[None], 13, 0), atol=1e-6)
    assert np.allclose(np.diff(chunk[2:, 3:6], axis=0), 0)  # no more turning


def test_unknown_action_space_and_bad_positions_raise():
    actions, positions, _ = _noisy_reach()
    with pytest.raises(ValueError, match="action space"):
        chunk_targets(actions, positions, 16, "absolute-joint")
    with pytest.raises(ValueError, match="positions must be"):
        chunk_targets(actions, positions[:, :2], 16, "relative")


def test_scheduler_moves_to_world_targets_from_the_measured_position():
    targets = np.tile(np.float32([0.3, 0.1, 0.2]), (4, 1))
    scheduler = ActionScheduler(None)
    scheduler.add_reply(0, {"actions": np.zeros((4, 7), np.float32), "targets": targets})
    np.testing.assert_allclose(scheduler.action(0, np.array([0.29, 0.1, 0.25]))[:3], [0.01, 0.0, -0.05], atol=1e-7)
    with pytest.raises(ValueError, match="measured gripper position"):
        scheduler.action(1)
