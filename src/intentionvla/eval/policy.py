"""What the harness drives: anything that maps an observation to an action chunk.

`EnginePolicy` wraps the inference engine (a trained checkpoint); `ExpertPolicy` wraps
the simulator's scripted expert (privileged state; an upper bound and a harness check).
Worker processes build their own policy from a `PolicySpec`: a checkpoint path, the
name "expert", or a picklable zero-argument callable returning a `Policy`.
"""
from __future__ import annotations

import json
import os
from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

EXPERT_NAMES = ("expert", "scripted-expert")


@dataclass
class ActionChunk:
    actions: np.ndarray  # (H, 7) float32, the action convention of docs/architecture.md
    reasoning: str = ""
    # True: actions[:, :3] are world-frame gripper position targets (a "relative" action
    # space policy, model.action_space.world_targets); each executed step moves to its
    # target from the measured position
    world_positions: bool = False


class Policy(ABC):
    """A closed-loop policy. `reset` is called after each env.reset, before the first `infer`."""

    name: str = "policy"
    policy_type: str = "unknown"

    def reset(self, env: Any, seed: int) -> None:
        """Prepare for a new rollout whose randomness derives from `seed`."""

    @abstractmethod
    def infer(self, obs: dict[str, Any], info: dict[str, Any], instruction: str) -> ActionChunk:
        """obs/info as returned by IntentionSimEnv -> the next action chunk."""


PolicySpec = str | os.PathLike | Callable[[], Policy]


class EnginePolicy(Policy):
    """A trained checkpoint run through `intentionvla.infer.engine.InferenceEngine`."""

    def __init__(self, engine: Any, name: str, policy_type: str, camera: str | None = None) -> None:
        self.engine, self.name, self.policy_type = engine, name, policy_type
        self.camera = camera or engine.config.camera  # the checkpoint's, as on the server
        self.seed, self.calls = 0, 0

    @classmethod
    def from_checkpoint(cls, path: str | os.PathLike, device: str = "cpu") -> EnginePolicy:
        from intentionvla.infer.engine import InferenceEngine

        path = Path(path)
        if not path.is_dir():
            raise FileNotFoundError(f"policy checkpoint folder not found: {path}")
        engine = InferenceEngine.from_checkpoint(path, device=device)  # as the server loads it
        return cls(engine, name=path.name, policy_type=checkpoint_policy_type(path))

    def reset(self, env: Any, seed: int) -> None:
        self.seed, self.calls = seed, 0

    def infer(self, obs: dict[str, Any], info: dict[str, Any], instruction: str) -> ActionChunk:
        # The diffusion noise of call n of a rollout depends only on (rollout seed, n).
        noise_seed = (self.seed * 1_000_003 + self.calls) & 0x7FFFFFFF
        self.calls += 1
        result = self.engine.infer(obs["images"][self.camera], instruction, obs["state"], seed=noise_seed)
        actions = np.asarray(result.actions, dtype=np.float32).reshape(-1, 7)  # (H, 7)
        return ActionChunk(actions, result.reasoning or "", bool(result.world_positions))


class ExpertPolicy(Policy):
    """The simulator's scripted expert behind the Policy interface (one action per call)."""

    name = "scripted-expert"
    policy_type = "scripted-expert"

    def __init__(self) -> None:
        from intentionvla.sim.expert import ScriptedExpert

        self.expert = ScriptedExpert()

    def reset(self, env: Any, seed: int) -> None:
        self.expert.reset(env, np.random.default_rng(seed))

    def infer(self, obs: dict[str, Any], info: dict[str, Any], instruction: str) -> ActionChunk:
        action = np.asarray(self.expert.act(obs, info), dtype=np.float32)  # (7,)
        return ActionChunk(action.reshape(1, 7))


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


def describe_policy(spec: PolicySpec) -> str:
    """A JSON-able description of the spec (for the results' config)."""
    if callable(spec) and not isinstance(spec, (str, os.PathLike)):
        return f"callable:{getattr(spec, '__module__', '?')}.{getattr(spec, '__qualname__', repr(spec))}"
    return str(spec)


def load_policy(spec: PolicySpec) -> Policy:
    if isinstance(spec, (str, os.PathLike)):
        if str(spec) in EXPERT_NAMES:
            return ExpertPolicy()
        return EnginePolicy.from_checkpoint(spec)
    if callable(spec):
        policy = spec()
        if not isinstance(policy, Policy):
            raise ValueError(f"policy factory {describe_policy(spec)} returned {type(policy).__name__}, not a Policy")
        return policy
    raise ValueError(f"policy must be a checkpoint path, 'expert' or a factory, got {spec!r}")
