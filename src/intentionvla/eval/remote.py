"""A policy server behind the one policy interface: eval's episodes (and `sim rollout`) run
a served checkpoint exactly as they run it in process. The camera comes from the server's
metadata (the checkpoint's), the noise seed of call n is sent with the request, so an
episode through the server replays the in-process one."""
from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from intentionvla.core.policy import SeededPolicy
from intentionvla.core.schema import CAMERA
from intentionvla.client import PolicyClient

WIRE_KEYS = ("image", "instruction", "state", "reasoning", "reuse_reasoning")


class RemotePolicy(SeededPolicy):
    def __init__(self, url: str, api_key: str | None = None, timeout_s: float = 30.0) -> None:
        self.client = PolicyClient(url, api_key=api_key, timeout_s=timeout_s)
        info = self.client.metadata.get("policy", {})
        self.name, self.policy_type = url, str(info.get("policy_type", "remote"))
        self.camera = str(info.get("camera", CAMERA))
        self.roundtrip_s: list[float] = []
        self.reset(0)

    def reset(self, seed: int) -> None:
        super().reset(seed)
        self.roundtrip_s = []

    def infer(self, observation: Mapping[str, Any]) -> dict[str, Any]:
        request = {k: observation[k] for k in WIRE_KEYS if observation.get(k) is not None}  # never "sim"
        request["state"] = np.asarray(request["state"], dtype=np.float32)
        request["seed"] = self.next_seed(observation)
        reply = self.client.infer(request)
        self.roundtrip_s.append(self.client.last_roundtrip_s)
        return reply

    def close(self) -> None:
        self.client.close()

    def __enter__(self) -> RemotePolicy:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
