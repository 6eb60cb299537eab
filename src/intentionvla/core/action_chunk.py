"""One action chunk, one value: built once where a policy produces it (the engine, through
`model.action_space.policy_chunk`; or `check_reply` from a plain reply) and read as is by
the policy's reply (core.policy), the chunk executor (eval.execution), the server's safety
gate (serve.safety) and the wire (`wire`: the reply's "actions" and "targets").

    actions     (T, 7) float32  per-step actions in the action convention (core.schema,
                                docs/architecture.md): what a robot executes open loop. For a
                                "relative" chunk: the deltas that reach its targets when every
                                step is tracked exactly.
    targets     (T, 3) float32  "relative" chunks only: world-frame position targets, tracked
                                against the measured position (model.action_space); None for
                                a "delta" chunk
    normalized  (T, 7) float32  the chunk as the model produced it, before un-normalization;
                                None where no model did (the scripted expert, a server's reply)

The executed action of step i is `step(i, position)`: `actions[i]`, with the position part
`targets[i] - position` for a chunk with targets.
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from .schema import ACTION_DIM

POSITION = slice(0, 3)  # the position part of an action (dx, dy, dz) and of a state (x, y, z)


@dataclass(frozen=True)
class ActionChunk:
    actions: np.ndarray  # (T, 7) float32: per-step actions (open loop; a relative chunk's deltas to its targets)
    targets: np.ndarray | None = None  # (T, 3) float32 world-frame position targets ("relative" only)
    normalized: np.ndarray | None = None  # (T, 7) float32: the model's normalized chunk (None: no model)

    def __len__(self) -> int:
        return len(self.actions)

    def checked(self) -> ActionChunk:
        """This chunk with float32 arrays (itself when they are already), or a ValueError
        naming what is wrong: a shape other than (T >= 1, 7) and (T, 3), a NaN or an Inf
        (a NaN never becomes a command). Done once, where a reply enters (core.policy.check_reply)."""
        actions = np.asarray(self.actions, dtype=np.float32)
        if actions.ndim != 2 or actions.shape[0] < 1 or actions.shape[1] != ACTION_DIM:
            raise ValueError(f"policy returned actions of shape {actions.shape}, expected (H, {ACTION_DIM})")
        targets = None if self.targets is None else np.asarray(self.targets, dtype=np.float32)
        if targets is not None and targets.shape != (len(actions), 3):
            raise ValueError(f"policy returned targets of shape {targets.shape}, expected ({len(actions)}, 3)")
        if not np.isfinite(actions).all() or (targets is not None and not np.isfinite(targets).all()):
            raise ValueError("policy returned a non-finite action (NaN or Inf)")
        if actions is self.actions and targets is self.targets:
            return self
        return replace(self, actions=actions, targets=targets)

    def step(self, i: int, position: np.ndarray | None = None) -> np.ndarray:
        """The action (7,) to execute at step i of the chunk; `position` (3,), the measured
        gripper position, is needed for a chunk with targets (position action = target - measured)."""
        action = self.actions[i].copy()
        if self.targets is not None:
            if position is None:
                raise ValueError("this chunk holds world-frame position targets: pass the measured gripper position")
            action[POSITION] = self.targets[i] - np.asarray(position, dtype=np.float32)
        return action

    def wire(self) -> dict[str, Any]:
        """The reply's arrays (core.policy, the server's wire format): "actions" (T, 7), and
        "targets" (T, 3) for a chunk with targets. The normalized chunk stays in process."""
        return {"actions": self.actions} if self.targets is None else {"actions": self.actions, "targets": self.targets}
