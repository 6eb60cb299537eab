"""The one chunk executor: when to ask the policy, which action to execute at each control
step (chunking or ACT's temporal ensembling), and when to ask for fresh reasoning. eval's
episodes run every policy through it, a policy server included (`sim rollout`)."""
from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from intentionvla.core.action_chunk import ActionChunk
from intentionvla.core.policy import check_reply


class ActionScheduler:
    """Decides when to query the policy and which action to execute at each control step.

    - Plain chunking: query every `steps_per_chunk` steps (None = the whole chunk) and
      execute the newest chunk's actions in order.
    - Temporal ensembling (ACT): query every `steps_per_chunk` steps (None = every step),
      keep every chunk that still covers the current step and execute the weighted mean
      of their predictions for it, weights exp(-decay * i) with i = 0 for the oldest.
    A query also happens whenever no chunk covers the current step (short chunks).
    The chunks are the replies' `ActionChunk`s as they are; one with world-frame position
    `targets` (a relative policy) is executed against the measured position given to
    `action`: position action = target - measured (`ActionChunk.step`).
    Reasoning refresh: with `refresh_every=k`, a query asks the policy to reuse its last
    reasoning (`request`) until k control steps have passed since the last fresh one.
    """

    def __init__(self, steps_per_chunk: int | None = None, temporal_ensemble: bool = False,
                 decay: float = 0.01, refresh_every: int | None = None) -> None:
        if steps_per_chunk is not None and steps_per_chunk < 1:
            raise ValueError(f"steps_per_chunk must be >= 1, got {steps_per_chunk}")
        if decay < 0:
            raise ValueError(f"ensemble decay must be >= 0, got {decay}")
        if refresh_every is not None and refresh_every < 1:
            raise ValueError(f"refresh_every must be >= 1 (or None: fresh reasoning every chunk), got {refresh_every}")
        self.period = steps_per_chunk or (1 if temporal_ensemble else None)
        self.ensemble, self.decay, self.refresh_every = temporal_ensemble, decay, refresh_every
        self.reset()

    def reset(self) -> None:
        self.chunks: list[tuple[int, ActionChunk]] = []  # (the step it was asked at, the chunk)
        self.last_query: int | None = None
        self.last_fresh: int | None = None  # the step of the last fresh reasoning
        self.fresh_reasonings = 0

    def _covering(self, t: int) -> list[tuple[int, ActionChunk]]:
        return [(start, chunk) for start, chunk in self.chunks if start <= t < start + len(chunk)]

    def needs_query(self, t: int) -> bool:
        if not self._covering(t):
            return True
        return self.period is not None and t - self.last_query >= self.period

    def request(self, t: int) -> dict[str, Any]:
        """Control fields of the query at step t: reuse the last reasoning while it is fresh."""
        fresh = self.last_fresh is not None and self.refresh_every is not None and t - self.last_fresh < self.refresh_every
        return {"reuse_reasoning": True} if fresh else {}

    def add_reply(self, t: int, reply: Mapping[str, Any]) -> dict[str, Any]:
        """A policy's reply (core.policy) to the query at step t -> the checked reply (its
        chunk, an `ActionChunk`, is the one executed)."""
        reply = check_reply(reply)
        if not reply.get("reasoning_reused", False):
            self.last_fresh, self.fresh_reasonings = t, self.fresh_reasonings + 1
        self.chunks = (self._covering(t) if self.ensemble else []) + [(t, reply["chunk"])]
        self.last_query = t
        return reply

    def action(self, t: int, position: np.ndarray | None = None) -> np.ndarray:
        """The action (7,) to execute at step t; `position` (3,), the measured gripper
        position, is needed when a chunk holds world-frame position targets."""
        covering = self._covering(t)
        if not covering:
            raise RuntimeError(f"no action chunk covers step {t}; query the policy first")
        # a chunk with targets needs the measured position: ActionChunk.step raises without it
        preds = np.stack([chunk.step(t - start, position) for start, chunk in covering])  # (N, 7), oldest first
        self.chunks = covering
        if not self.ensemble:
            return preds[-1]
        weights = np.exp(-self.decay * np.arange(len(preds)))  # (N,)
        return (weights[:, None] * preds).sum(0).astype(np.float32) / weights.sum()
