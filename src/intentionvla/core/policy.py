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
    "chunk"        core.action_chunk.ActionChunk: per-step actions (H, 7) (the action
                   convention: what a robot executes open loop), a "relative" policy's
                   world-frame position targets (H, 3) (each step is executed against the
                   measured position, model.action_space), a model's normalized chunk
    or, from a policy that builds no chunk (the scripted expert, a ladder rung, a policy
    server's reply), the chunk's arrays: "actions" (H, 7) float32 [+ "targets" (H, 3)]
    "reasoning"    str
    optional: "reasoning_reused" bool, "timing" {stage: seconds}, "decode_steps" int (model
    passes while decoding)
`check_reply` turns either into the checked reply with one "chunk", which the chunk
executor and the server's safety gate read.
"""
from __future__ import annotations

from collections.abc import Mapping
from typing import Any, Protocol

from .action_chunk import ActionChunk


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
    """A policy's reply with its chunk as one checked `ActionChunk` under "chunk" (float32
    arrays; the plain "actions" / "targets" become it), or a ValueError naming what is wrong
    (a NaN never becomes a command)."""
    chunk = reply.get("chunk") if isinstance(reply, Mapping) else None
    if chunk is None and isinstance(reply, Mapping) and "actions" in reply:
        chunk = ActionChunk(reply["actions"], reply.get("targets"))
    if not isinstance(chunk, ActionChunk):
        raise ValueError(f"a policy reply must be a dict with 'actions' (or an ActionChunk 'chunk'), "
                         f"got {type(reply).__name__}")
    out = {k: v for k, v in reply.items() if k not in ("actions", "targets")}
    out["chunk"] = chunk.checked()
    out["reasoning"] = str(reply.get("reasoning", ""))
    return out
