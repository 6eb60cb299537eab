"""The one policy interface. eval's episodes, the server, `sim rollout` and the latency
benchmark drive every policy through it: a checkpoint (infer.policy.CheckpointPolicy), the
scripted expert, a ladder rung, or a policy server (eval.remote.RemotePolicy).

    policy.camera                         whose frame observation["image"] holds (None: no image)
    policy.reset(seed)                    a new episode: the noise of call n derives from (seed, n)
    policy.infer(observation) -> reply    the next action chunk

observation:
    "image"        (H, W, 3) uint8 RGB from `policy.camera`
    "instruction"  str
    "state"        (7,) float32 end-effector state (core.schema)
    optional: "reasoning" str (use it, skip decoding), "reuse_reasoning" bool (this policy's
    last reasoning), "seed" int (this call's noise instead of (seed, n)), "sim" dict (the
    simulator's info: privileged policies only; never sent over the network)
reply:
    "actions"      (H, 7) float32 per-step actions (the action convention: what a robot
                   executes open loop)
    "reasoning"    str
    optional: "targets" (H, 3) float32 world-frame position targets (a "relative" policy:
    each step is executed against the measured position, model.action_space),
    "reasoning_reused" bool, "timing" {stage: seconds}, "decode_steps" int (model passes
    while decoding)
"""
from __future__ import annotations

from collections.abc import Mapping
from typing import Any, Protocol

import numpy as np

from .schema import ACTION_DIM


class Policy(Protocol):
    camera: str | None

    def reset(self, seed: int) -> None: ...

    def infer(self, observation: Mapping[str, Any]) -> dict[str, Any]: ...


def noise_seed(episode_seed: int, call: int) -> int:
    """The diffusion noise seed of call `call` of an episode: a function of both only, so an
    episode replays the same wherever (in process, in a worker, through the server) it runs."""
    return (int(episode_seed) * 1_000_003 + int(call)) & 0x7FFFFFFF


class SeededPolicy:
    """Bookkeeping most policies share: the episode seed and the call count."""

    camera: str | None = None
    episode_seed = 0
    call_count = 0  # calls since the last reset

    def reset(self, seed: int) -> None:
        self.episode_seed, self.call_count = int(seed), 0

    def next_seed(self, observation: Mapping[str, Any]) -> int:
        """This call's noise seed: the observation's "seed", else (episode seed, call n)."""
        seed = observation.get("seed")
        if seed is None:
            seed = noise_seed(self.episode_seed, self.call_count)
        self.call_count += 1
        return int(seed)


def check_reply(reply: Mapping[str, Any]) -> dict[str, Any]:
    """A policy's reply with its arrays as float32, or a ValueError naming what is wrong
    (a NaN never becomes a command)."""
    if not isinstance(reply, Mapping) or "actions" not in reply:
        raise ValueError(f"a policy reply must be a dict with 'actions', got {type(reply).__name__}")
    out = dict(reply)
    actions = np.asarray(reply["actions"], dtype=np.float32)
    if actions.ndim != 2 or actions.shape[0] < 1 or actions.shape[1] != ACTION_DIM:
        raise ValueError(f"policy returned actions of shape {actions.shape}, expected (H, {ACTION_DIM})")
    out["actions"] = actions
    if reply.get("targets") is not None:
        targets = np.asarray(reply["targets"], dtype=np.float32)
        if targets.shape != (len(actions), 3):
            raise ValueError(f"policy returned targets of shape {targets.shape}, expected ({len(actions)}, 3)")
        out["targets"] = targets
    if not all(np.isfinite(out[k]).all() for k in ("actions", "targets") if k in out):
        raise ValueError("policy returned a non-finite action (NaN or Inf)")
    out["reasoning"] = str(reply.get("reasoning", ""))
    return out
