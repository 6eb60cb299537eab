"""What the harness drives: any `core.policy.Policy`. A `PolicySpec` names one so worker
processes can build their own: a checkpoint folder (`infer.policy.CheckpointPolicy`), the
name "expert" (the simulator's scripted expert: privileged state, an upper bound and a
harness check), a policy server's ws:// address (`eval.remote.RemotePolicy`), or a
picklable zero-argument callable returning a Policy.
"""
from __future__ import annotations

import json
import os
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from intentionvla.core.execution import checked_steps, checkpoint_steps_per_chunk
from intentionvla.core.policy import Policy
from intentionvla.core.schema import ACTION_DIM

EXPERT_NAMES = ("expert", "scripted-expert")
REMOTE_PREFIXES = ("ws://", "wss://")

PolicySpec = str | os.PathLike | Callable[[], Policy]


class ExpertPolicy:
    """The simulator's scripted expert behind the Policy interface (one action per call;
    it reads the privileged observation["sim"])."""

    name = "scripted-expert"
    policy_type = "scripted-expert"
    camera = None

    def __init__(self) -> None:
        from intentionvla.sim.expert import ScriptedExpert

        self.expert = ScriptedExpert()
        self.seed: int | None = None

    def reset(self, seed: int) -> None:
        self.seed = int(seed)  # the expert plans on its first call, when it sees the task

    def infer(self, observation: Mapping[str, Any]) -> dict[str, Any]:
        info = observation.get("sim")
        if info is None:
            raise ValueError("the scripted expert needs the simulator's info (observation['sim'])")
        if self.seed is not None:
            from intentionvla.sim.tasks import get_task

            self.expert.reset(get_task(info["task"]), np.random.default_rng(self.seed))
            self.seed = None
        action = np.asarray(self.expert.act({"state": observation["state"]}, info), dtype=np.float32)  # (7,)
        return {"actions": action.reshape(1, ACTION_DIM), "reasoning": ""}


def checkpoint_config(path: str | os.PathLike) -> dict[str, Any]:
    """A checkpoint's config.json (JSON only; {} when absent or unreadable)."""
    try:
        data = json.loads((Path(path) / "config.json").read_text())
    except (OSError, json.JSONDecodeError):
        return {}
    return data if isinstance(data, dict) else {}


def checkpoint_policy_type(path: str | os.PathLike) -> str:
    """`policy_type` from a checkpoint's config.json, or 'unknown'."""
    data = checkpoint_config(path)
    for source in (data, data.get("policy")):
        if isinstance(source, dict) and isinstance(source.get("policy_type"), str):
            return source["policy_type"]
    return "unknown"


def steps_per_chunk_for(spec: PolicySpec, given: int | None, temporal_ensemble: bool = False,
                        served: Mapping[str, Any] | None = None) -> tuple[int | None, str]:
    """(actions executed per call of `spec`, where the number comes from): `given` ("given",
    a flag); else, without temporal ensembling (which asks every step), what a policy server
    recommends (`served`: its metadata's "policy" section; "server") or a checkpoint folder
    ("checkpoint", checkpoint_steps_per_chunk); else None ("default": the whole chunk, or
    1 with temporal ensembling)."""
    if given is not None:
        return given, "given"
    if temporal_ensemble:
        return None, "default"
    if served is not None:
        recommended, source = checked_steps(served.get("steps_per_chunk"), "the policy server's metadata"), "server"
    elif isinstance(spec, (str, os.PathLike)) and not is_remote(spec) and str(spec) not in EXPERT_NAMES:
        recommended, source = checkpoint_steps_per_chunk(spec), "checkpoint"
    else:
        recommended = None
    return (None, "default") if recommended is None else (recommended, source)


def is_remote(spec: PolicySpec) -> bool:
    return isinstance(spec, str) and spec.startswith(REMOTE_PREFIXES)


def remote_metadata(url: str) -> dict[str, Any]:
    """What a policy server says it serves (its metadata's "policy": type, camera, schema,
    steps per chunk), read over one short connection (a ConnectionError names an
    unreachable server)."""
    from intentionvla.client import PolicyClient

    with PolicyClient(url, api_key=os.environ.get("INTENTIONVLA_API_KEY")) as client:
        return dict(client.metadata.get("policy", {}))


def describe_policy(spec: PolicySpec) -> str:
    """A JSON-able description of the spec (for the results' config)."""
    if callable(spec) and not isinstance(spec, (str, os.PathLike)):
        return f"callable:{getattr(spec, '__module__', '?')}.{getattr(spec, '__qualname__', repr(spec))}"
    return str(spec)


def load_policy(spec: PolicySpec) -> Policy:
    if is_remote(spec):
        from intentionvla.eval.remote import RemotePolicy

        return RemotePolicy(str(spec), api_key=os.environ.get("INTENTIONVLA_API_KEY"))
    if isinstance(spec, (str, os.PathLike)):
        if str(spec) in EXPERT_NAMES:
            return ExpertPolicy()
        from intentionvla.infer.policy import CheckpointPolicy

        return CheckpointPolicy.from_checkpoint(spec)
    if callable(spec):
        policy = spec()
        if not all(callable(getattr(policy, m, None)) for m in ("reset", "infer")) or not hasattr(policy, "camera"):
            raise ValueError(f"policy factory {describe_policy(spec)} returned {type(policy).__name__}, which lacks "
                             f"the Policy interface (camera, reset(seed), infer(observation) -> reply)")
        return policy
    raise ValueError(f"policy must be a checkpoint path, 'expert', a ws:// address or a factory, got {spec!r}")
