"""Client-side action-chunk broker with a compact-reasoning refresh policy.

Each server reply is a chunk of H actions. The broker executes the first
`steps_per_chunk` of them (all of them when None), then asks again. Reasoning refresh:
with `refresh_every=None` every request decodes fresh compact reasoning; with
`refresh_every=k` a request sets `reuse_reasoning=True` (the server then skips decoding
and reuses this connection's last reasoning) until k control steps have passed since the
last fresh decode.
"""
from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np


class ChunkSource(Protocol):
    def infer(self, obs: dict[str, Any]) -> dict[str, Any]: ...


@dataclass
class BrokerStats:
    requests: int = 0
    fresh_reasonings: int = 0
    roundtrip_s: list[float] = field(default_factory=list)
    reasonings: list[str] = field(default_factory=list)  # one per request
    server_timing: list[dict] = field(default_factory=list)


class ChunkBroker:
    def __init__(self, source: ChunkSource, steps_per_chunk: int | None = None,
                 refresh_every: int | None = None) -> None:
        if steps_per_chunk is not None and steps_per_chunk < 1:
            raise ValueError(f"steps_per_chunk must be >= 1, got {steps_per_chunk}")
        if refresh_every is not None and refresh_every < 1:
            raise ValueError(f"refresh_every must be >= 1 (or omitted for every chunk), got {refresh_every}")
        self.source = source
        self.steps_per_chunk = steps_per_chunk
        self.refresh_every = refresh_every
        self.reset()

    def reset(self) -> None:
        """Start a new episode: drop queued actions, force a fresh reasoning."""
        self._queue: deque[np.ndarray] = deque()
        self._step = 0
        self._last_refresh_step: int | None = None
        self.stats = BrokerStats()

    def _wants_reuse(self) -> bool:
        return (self.refresh_every is not None and self._last_refresh_step is not None
                and self._step - self._last_refresh_step < self.refresh_every)

    def act(self, obs: dict[str, Any]) -> np.ndarray:
        """The next action (7,) for `obs`; requests a new chunk when the queue is empty."""
        if not self._queue:
            request = dict(obs)
            if self._wants_reuse():
                request["reuse_reasoning"] = True
            reply = self.source.infer(request)
            chunk = np.asarray(reply["actions"], dtype=np.float32)  # (H, 7)
            self._queue.extend(chunk[: self.steps_per_chunk])
            if not reply.get("reasoning_reused", False):
                self._last_refresh_step = self._step
                self.stats.fresh_reasonings += 1
            self.stats.requests += 1
            self.stats.reasonings.append(str(reply.get("reasoning", "")))
            self.stats.server_timing.append(dict(reply.get("server_timing", {})))
            self.stats.roundtrip_s.append(float(getattr(self.source, "last_roundtrip_s", 0.0)))
        self._step += 1
        return self._queue.popleft()
