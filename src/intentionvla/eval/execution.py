"""Turning action chunks into per-step actions: chunk execution and temporal ensembling."""
from __future__ import annotations

import numpy as np

from intentionvla.model.action_space import to_env_action


class ActionScheduler:
    """Decides when to query the policy and which action to execute at each control step.

    - Plain chunking: query every `steps_per_chunk` steps (None = the whole chunk) and
      execute the newest chunk's actions in order.
    - Temporal ensembling (ACT): query every `steps_per_chunk` steps (None = every step),
      keep every chunk that still covers the current step and execute the weighted mean
      of their predictions for it, weights exp(-decay * i) with i = 0 for the oldest.
    A query also happens whenever no chunk covers the current step (short chunks).
    A chunk of world-frame position targets (`world_positions`) becomes position deltas
    from the measured position given to `action`.
    """

    def __init__(self, steps_per_chunk: int | None = None, temporal_ensemble: bool = False,
                 decay: float = 0.01) -> None:
        if steps_per_chunk is not None and steps_per_chunk < 1:
            raise ValueError(f"steps_per_chunk must be >= 1, got {steps_per_chunk}")
        if decay < 0:
            raise ValueError(f"ensemble decay must be >= 0, got {decay}")
        self.period = steps_per_chunk or (1 if temporal_ensemble else None)
        self.ensemble, self.decay = temporal_ensemble, decay
        self.reset()

    def reset(self) -> None:
        self.chunks: list[tuple[int, np.ndarray, bool]] = []  # (start step, (H, 7), world positions), oldest first
        self.last_query: int | None = None

    def _covering(self, t: int) -> list[tuple[int, np.ndarray, bool]]:
        return [c for c in self.chunks if c[0] <= t < c[0] + len(c[1])]

    def needs_query(self, t: int) -> bool:
        if not self._covering(t):
            return True
        return self.period is not None and t - self.last_query >= self.period

    def add_chunk(self, t: int, actions: np.ndarray, world_positions: bool = False) -> None:
        actions = np.asarray(actions, dtype=np.float32)
        if actions.ndim != 2 or actions.shape[0] < 1 or actions.shape[1] != 7:
            raise ValueError(f"policy returned actions of shape {actions.shape}, expected (H, 7)")
        self.chunks = (self._covering(t) if self.ensemble else []) + [(t, actions, bool(world_positions))]
        self.last_query = t

    def action(self, t: int, position: np.ndarray | None = None) -> np.ndarray:
        """The action (7,) to execute at step t; `position` (3,), the measured gripper
        position, is needed when a chunk holds world-frame position targets."""
        covering = self._covering(t)
        if not covering:
            raise RuntimeError(f"no action chunk covers step {t}; query the policy first")
        if position is None and any(world for _, _, world in covering):
            raise ValueError("this chunk holds world-frame position targets: pass the measured gripper position")
        self.chunks = covering
        preds = np.stack([to_env_action(a[t - s], position) if world else a[t - s]
                          for s, a, world in covering])  # (N, 7), oldest first
        if not self.ensemble:
            return preds[-1]
        weights = np.exp(-self.decay * np.arange(len(preds)))  # (N,)
        return (weights[:, None] * preds).sum(0).astype(np.float32) / weights.sum()
