"""Small real policies and observations for the serve tests (the server accepts any
core.policy.Policy that declares an `observation_schema`)."""
from __future__ import annotations

import threading
import time
import numpy as np
from intentionvla.core.policy import SeededPolicy
from intentionvla.serve.schema import default_observation_schema


class ScriptedPolicy(SeededPolicy):
    """Returns `chunk` (H, 7); reasoning names the instruction and the call number;
    records what it was given and whether two calls ever overlapped."""

    observation_schema = default_observation_schema()
    metadata = {"policy_type": "test", "action_horizon": 4}
    camera = "front"

    def __init__(self, chunk: np.ndarray | None = None, delay_s: float = 0.0) -> None:
        self.chunk = np.full((4, 7), 0.01, np.float32) if chunk is None else chunk
        self.delay_s = delay_s
        self.calls: list[dict] = []
        self.overlapped = False
        self._busy = threading.Lock()

    def infer(self, observation):
        if not self._busy.acquire(blocking=False):
            self.overlapped = True
            self._busy.acquire()
        try:
            reasoning = observation.get("reasoning")
            self.calls.append({"image": observation["image"], "instruction": observation["instruction"],
                               "state": observation.get("state"), "reasoning": reasoning,
                               "seed": self.next_seed(observation)})
            time.sleep(self.delay_s)
            # The first image pixel goes into the action so a test can tell clients apart.
            chunk = self.chunk.copy()
            chunk[:, 6] = observation["image"][0, 0, 0] / 255.0
            text = reasoning if reasoning is not None else f"move to {observation['instruction']} #{len(self.calls)}"
            return {"actions": chunk, "reasoning": text, "reasoning_reused": reasoning is not None,
                    "timing": {"decode_s": 0.0 if reasoning else 0.001, "total_s": self.delay_s}}
        finally:
            self._busy.release()


def observation(pixel: int = 0, **extra) -> dict:
    obs = {"image": np.full((32, 32, 3), pixel, np.uint8), "instruction": "the cup",
           "state": np.array([0.3, 0.0, 0.2, 0, 0, 0, 1.0], np.float32)}
    obs.update(extra)
    return obs
