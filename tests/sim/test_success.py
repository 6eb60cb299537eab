import mujoco
import numpy as np

from intentionvla.sim.env import IntentionSimEnv
from intentionvla.sim.expert import ScriptedExpert
from intentionvla.sim.rotations import yaw_quat


def _put_target(env, xyz, yaw=0.0):
    body = env.model.body(f"obj/{env.task.target}")
    adr = env.model.jnt_qposadr[body.jntadr[0]]
    env.data.qpos[adr:adr + 3] = xyz
    env.data.qpos[adr + 3:adr + 7] = yaw_quat(yaw)
    env.data.qvel[env.model.jnt_dofadr[body.jntadr[0]]:][:6] = 0
    mujoco.mj_forward(env.model, env.data)


def _hold_still(env, steps, gripper=1.0):
    info = None
    for _ in range(steps):
        _, _, terminated, _, info = env.step(np.array([0, 0, 0, 0, 0, 0, gripper]))
        if terminated:
            break
    return info


def test_resting_on_the_placement_is_success(small_env):
    _, info = small_env.reset(seed=3, options={"task": "rag_on_hand"})
    hand = info["object_poses"]["hand"]
    _put_target(small_env, [hand[0], hand[1], 0.03])
    info = _hold_still(small_env, 8)
    assert info["placed"] and info["success"]


def test_object_on_the_table_elsewhere_is_not_success(small_env):
    small_env.reset(seed=3, options={"task": "rag_on_hand"})
    info = _hold_still(small_env, 6)
    assert not info["placed"] and not info["success"]


def test_object_held_in_the_air_above_the_target_is_not_success(small_env):
    obs, info = small_env.reset(seed=6, options={"task": "marker_on_hand"})
    expert = ScriptedExpert()
    expert.reset(small_env.task, np.random.default_rng(0))
    for _ in range(120):  # run the expert until it carries the marker
        obs, _, _, _, info = small_env.step(expert.act(obs, info))
        if expert.plan.phase == "lower":
            break
    assert info["grasped"]
    seen_success = False
    for _ in range(8):  # hover and keep holding: never a success
        obs, _, terminated, _, info = small_env.step(np.array([0, 0, 0, 0, 0, 0, 0.0]))
        seen_success |= info["success"] or terminated
    assert info["grasped"] and not seen_success


def test_object_still_gripped_on_the_target_is_not_success(small_env):
    obs, info = small_env.reset(seed=6, options={"task": "marker_on_hand"})
    expert = ScriptedExpert()
    expert.reset(small_env.task, np.random.default_rng(0))
    for _ in range(160):
        obs, _, _, _, info = small_env.step(expert.act(obs, info))
        if expert.plan.phase == "release":  # lowered onto the hand, fingers still closed
            break
    for _ in range(6):
        obs, _, terminated, _, info = small_env.step(np.array([0, 0, 0, 0, 0, 0, 0.0]))
        assert not info["success"] and not terminated
    assert info["grasped"] and info["placed"]


def test_moving_hand_moves_once():
    env = IntentionSimEnv(cameras=())
    _, info = env.reset(seed=2, options={"task": "phone_on_moving_hand"})
    start = info["object_poses"]["moving_hand"][:2].copy()
    positions = []
    for _ in range(env.hand_moves[0].step + 15):
        _, _, _, _, info = env.step(np.array([0, 0, 0, 0, 0, 0, 1.0]))
        positions.append(info["object_poses"]["moving_hand"][:2].copy())
    positions = np.array(positions)
    assert np.linalg.norm(positions[-1] - start) > 0.05
    assert np.allclose(positions[: env.hand_moves[0].step - 1], start)
    assert np.allclose(positions[-3:], positions[-1])  # then it stays
    env.close()
