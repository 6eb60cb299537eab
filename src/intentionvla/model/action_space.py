"""What a policy's action chunk means: the action space (one home for encode and decode).

    "delta" (the paper's, the default): step k of a chunk is the end-effector pose change
        of control step t+k, exactly the environment's action (docs/architecture.md):
        position change applied to the measured position, orientation change to the
        commanded orientation, gripper opening.
    "relative": step k is a target relative to the observation the chunk was predicted
        from: the position p_{t+k} + a_{t+k} - p_t (where step t+k sent the gripper, seen
        from p_t), the orientation as the running sum of the step changes, the gripper
        opening as is. A chunk is executed against the measured position at every step
        (position action = target - measured), so one step's tracking error does not carry
        into the next, and a demonstration's position targets do not inherit the noise that
        DART injected into the executed steps.

Training chunks come from `chunk_targets`; a predicted chunk becomes the policy's
`core.action_chunk.ActionChunk` through `policy_chunk` (at inference): a relative chunk's
world-frame targets (`world_targets`) and the open-loop deltas that reach them (what a
robot without feedback executes), which the chunk executor replaces by target - measured.
"""
from __future__ import annotations

import numpy as np

from intentionvla.core.action_chunk import ActionChunk

ACTION_SPACES = ("delta", "relative")
POS, ROT, GRIP = slice(0, 3), slice(3, 6), 6


def check_action_space(name: str) -> str:
    if name not in ACTION_SPACES:
        raise ValueError(f"action space must be one of {list(ACTION_SPACES)}, got {name!r}")
    return name


def chunk_targets(actions: np.ndarray, positions: np.ndarray | None, horizon: int, action_space: str) -> np.ndarray:
    """One episode's per-step actions (T, 7) and gripper positions (T, 3; "relative" only)
    -> the training chunk of every frame (T, horizon, 7). Past the episode's end a chunk
    holds still with the final gripper command (delta: zero motion; relative: the last target)."""
    check_action_space(action_space)
    actions = np.asarray(actions, dtype=np.float64)
    t_len = len(actions)
    pad = np.zeros((horizon, actions.shape[1]))
    pad[:, GRIP] = actions[-1, GRIP]
    padded = np.concatenate([actions, pad])  # (T + H, 7)
    index = np.arange(t_len)[:, None] + np.arange(horizon)[None]  # (T, H)
    chunks = padded[index]  # (T, H, 7)
    if action_space == "delta":
        return chunks.astype(np.float32)
    positions = np.asarray(positions, dtype=np.float64)
    if positions.shape != (t_len, 3):
        raise ValueError(f"positions must be (T, 3) = ({t_len}, 3), got {positions.shape}")
    sent = positions + actions[:, POS]  # (T, 3) where each step sent the gripper
    sent = np.concatenate([sent, np.repeat(sent[-1:], horizon, axis=0)])  # hold the last target
    out = chunks.copy()
    out[..., POS] = sent[index] - positions[:, None]
    out[..., ROT] = np.cumsum(chunks[..., ROT], axis=1)
    return out.astype(np.float32)


def world_targets(chunk: np.ndarray, position: np.ndarray) -> np.ndarray:
    """A predicted "relative" chunk (H, 7) and the gripper position it was predicted at (3,)
    -> (H, 7): world-frame position targets, per-step orientation changes, gripper."""
    chunk = np.asarray(chunk, dtype=np.float32)
    out = chunk.copy()
    out[:, POS] = chunk[:, POS] + np.asarray(position, dtype=np.float32)[None]
    out[:, ROT] = np.diff(chunk[:, ROT], axis=0, prepend=np.zeros((1, 3), np.float32))
    return out


def open_loop_deltas(world: np.ndarray, position: np.ndarray) -> np.ndarray:
    """A `world_targets` chunk (H, 7) and the gripper position it was predicted at (3,) ->
    the environment's delta actions (H, 7) that reach each target if every step is tracked
    exactly (what a client that cannot feed back its measured position executes)."""
    world = np.asarray(world, dtype=np.float32)
    out = world.copy()
    out[:, POS] = np.diff(world[:, POS], axis=0, prepend=np.asarray(position, dtype=np.float32)[None])
    return out


def target_reply(world: np.ndarray, position: np.ndarray) -> dict[str, np.ndarray]:
    """A `world_targets` chunk (H, 7) predicted at gripper position (3,) -> the reply's
    "actions" (H, 7) open-loop deltas and "targets" (H, 3) world-frame positions."""
    world = np.asarray(world, dtype=np.float32)
    return {"actions": open_loop_deltas(world, position), "targets": world[:, POS].copy()}


def policy_chunk(chunk: np.ndarray, action_space: str, position: np.ndarray | None = None,
                 normalized: np.ndarray | None = None) -> ActionChunk:
    """A predicted chunk (H, 7), un-normalized, in `action_space`, the gripper position it was
    predicted at (3,; "relative" only) and the model's normalized chunk (H, 7) -> the one
    `ActionChunk` the policy replies: per-step actions, and a relative chunk's targets."""
    chunk = np.asarray(chunk, dtype=np.float32)
    normalized = None if normalized is None else np.asarray(normalized, dtype=np.float32)
    if check_action_space(action_space) == "delta":
        return ActionChunk(chunk, None, normalized)
    if position is None:
        raise ValueError("a relative chunk needs the gripper position it was predicted at")
    position = np.asarray(position, dtype=np.float32)
    reply = target_reply(world_targets(chunk, position), position)
    return ActionChunk(reply["actions"], reply["targets"], normalized)
