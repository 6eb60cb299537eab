"""A trained checkpoint behind the one policy interface (core.policy): what `eval` runs in
process and what `intentionvla serve` puts on the network, so both decode the same way
(the checkpoint's prompt, camera and reasoning vocabulary) and reply the same chunk."""
from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from ..core.policy import SeededPolicy
from .engine import InferenceEngine, InferenceResult


def chunk_reply(result: InferenceResult) -> dict[str, Any]:
    """An engine result -> the reply of core.policy: the engine's `ActionChunk` as is under
    "chunk", the reasoning and the timing."""
    return {"chunk": result.chunk, "reasoning": str(result.reasoning),
            "timing": {k: float(v) for k, v in result.timing.items()},
            "stop_reason": result.stop_reason, "decode_steps": int(result.decode_steps)}


class CheckpointPolicy(SeededPolicy):
    """`InferenceEngine` + the episode bookkeeping: the diffusion noise of call n of an
    episode is seeded by (episode seed, n) unless the observation names a "seed".
    Free decoding drafts from the episode's previous chain (`draft_reasoning`, engine.infer)."""

    def __init__(self, engine: InferenceEngine, name: str = "policy", draft_reasoning: bool = True) -> None:
        self.engine, self.name, self.draft_reasoning = engine, name, draft_reasoning
        self.policy_type = engine.config.policy_type
        self.camera = engine.config.camera  # the checkpoint's
        self.last_reasoning: str | None = None
        self._last_ids: list[int] = []  # the previous call's reasoning tokens, this episode
        self.reset(0)

    @classmethod
    def from_checkpoint(cls, path: str | os.PathLike, device: str = "cpu", **engine_kwargs: Any) -> CheckpointPolicy:
        path = Path(path)
        if not path.is_dir():
            raise FileNotFoundError(f"policy checkpoint folder not found: {path}")
        return cls(InferenceEngine.from_checkpoint(path, device=device, **engine_kwargs), name=path.name)

    @property
    def observation_schema(self) -> dict[str, Any]:
        return {**self.engine.observation_schema, "camera": self.camera}

    def reset(self, seed: int) -> None:
        super().reset(seed)
        self.last_reasoning = None
        self._last_ids = []

    def infer(self, observation: Mapping[str, Any]) -> dict[str, Any]:
        reasoning = observation.get("reasoning")
        if reasoning is None and observation.get("reuse_reasoning"):
            reasoning = self.last_reasoning
        result = self.engine.infer(observation["image"], observation["instruction"], observation.get("state"), reasoning,
                                   seed=self.next_seed(observation),
                                   draft=self._last_ids if self.draft_reasoning else None)
        self.last_reasoning = str(result.reasoning)
        self._last_ids = list(result.reasoning_ids)
        return {**chunk_reply(result), "reasoning_reused": reasoning is not None}
