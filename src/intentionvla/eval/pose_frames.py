"""A policy's own rollouts, labelled with the simulator's true poses, for refining its
object_poses localizer (train.pose_head; docs/training.md):

    collect_pose_frames(policy_dir, suites, trials, seed, every, out) -> summary
        roll the policy out on eval's plan (runner, seeds, chunk execution); every
        `every`-th control step keep the frozen pose maps (T, 128) fp16, the end-effector
        state (7,), the true poses (10,) and the two objects' indices (2,) -> one
        rollout-frames file (data.pose_frames), with the camera's calibration

    collect_grounding_frames(policy_dir, episodes, seed, every, out) -> summary
        the scripted expert on grounding scenes (sim.tasks.grounding_task: a training
        object onto / into another look of a kind, e.g. a white plate), the same frames
        labelled with the two objects' kinds, and per scene in the summary its
        instructions, objects ("looks"), their kinds, every object in it ("scene") and its
        number of kept frames (for the text namer) -> one rollout-frames file

Collect on seeds the evaluation does not use (the CLI's default: seed 1; eval's is 0).
"""
from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch
from tqdm.auto import tqdm

from intentionvla.data.pose_frames import FRAME_KEYS, write_pose_frames

MAPS_BATCH = 64  # frames per pass of the frozen CNN
GROUNDING_SEED = 700000  # grounding scenes' default seed: far from every suite's and recording's
GROUNDING_EVERY = 4  # grounding scenes: keep every 4th control step (the expert moves steadily)


class _KeepFrames:
    """An env wrapper keeping every `every`-th step's frame, state, true poses and objects."""

    def __init__(self, env, camera: str, every: int, object_index) -> None:
        self.env, self.camera, self.every, self.object_index = env, camera, every, object_index
        self.images: list[np.ndarray] = []
        self.rows: dict[str, list] = {k: [] for k in FRAME_KEYS[1:]}
        self._step, self._objects = 0, None

    def reset(self, *args, **kwargs):
        from intentionvla.core.grammar import humanize

        obs, info = self.env.reset(*args, **kwargs)
        self._step = 0
        self._objects = self.object_index([(humanize(info["target_object"]), humanize(info["placement_object"]))])[0]
        self._keep(obs, info)
        return obs, info

    def step(self, action):
        out = self.env.step(action)
        self._step += 1
        if self._step % self.every == 0:
            self._keep(out[0], out[4])
        return out

    def _keep(self, obs, info) -> None:
        self.images.append(obs["images"][self.camera])
        self.rows["raw_state"].append(np.asarray(obs["state"], dtype=np.float32))
        self.rows["env_state"].append(np.asarray(info["environment_state"], dtype=np.float32))
        self.rows["objects"].append(self._objects)

    def __getattr__(self, name):
        return getattr(self.env, name)


def _write(out, head, env: _KeepFrames, calibration: dict, summary: dict[str, Any]) -> dict[str, Any]:
    """The kept frames' pose maps (the head's frozen CNN) + their rows -> the file at `out`,
    its summary also holding the catalog's kinds and descriptions (what training reads of the
    objects: train imports no simulator)."""
    from intentionvla.sim.objects import kind_name, load_catalog

    catalog = {name: {"kind": kind_name(name), "description": spec.description} for name, spec in load_catalog().items()}
    maps = torch.cat([head.maps(np.stack(env.images[i:i + MAPS_BATCH])).to(torch.float16).cpu()
                      for i in range(0, len(env.images), MAPS_BATCH)])  # (n, T, 128)
    tensors = {"maps": maps, **{k: torch.from_numpy(np.stack([np.asarray(v) for v in rows]))
                                for k, rows in env.rows.items()}}
    summary = {**summary, "frames": int(maps.shape[0]), "catalog": catalog}
    write_pose_frames(out, tensors, summary, calibration)
    return summary


def collect_grounding_frames(policy_dir: str | Path, episodes: int, seed: int, every: int, out: str | Path,
                             progress: bool = True) -> dict[str, Any]:
    """The scripted expert on `episodes` grounding scenes (sim.tasks.grounding_task, scene k
    drawn and reset with seed + k), every `every`-th control step kept, its objects labelled
    by kind (sim.objects.kind_name); maps from `policy_dir`'s object_poses head (its frozen
    CNN and image size) -> a rollout-frames file at `out` whose summary also describes each
    scene (its "episodes") -> the summary."""
    from intentionvla.infer.policy import CheckpointPolicy
    from intentionvla.sim.expert import ScriptedExpert
    from intentionvla.sim.objects import kind_name
    from intentionvla.sim.tasks import grounding_task

    from .runner import make_env

    if episodes < 1 or every < 1:
        raise ValueError(f"--episodes and --every must be >= 1, got {episodes} and {every}")
    policy = CheckpointPolicy.from_checkpoint(policy_dir)
    head = policy.engine.policy.object_poses
    if head is None:
        raise ValueError(f"{policy_dir} was built without a pose head: it has no localizer to collect frames for")
    kinds: list[str] = []

    def kind_index(pairs):
        named = [[kind_name(n) for n in pair] for pair in pairs]
        kinds.extend(k for k in dict.fromkeys(k for pair in named for k in pair) if k not in kinds)
        return torch.tensor([[kinds.index(k) for k in pair] for pair in named], dtype=torch.long)

    env = _KeepFrames(make_env({"cameras": (policy.camera,), "image_size": head.image_size}), policy.camera, every,
                      kind_index)
    rng, successes, scenes = np.random.default_rng(seed), 0, []
    try:
        for k in tqdm(range(episodes), desc="grounding scenes", disable=not progress, dynamic_ncols=True):
            task = grounding_task(k, rng)
            kept = len(env.images)
            obs, info = env.reset(seed=seed + k, options={"task": task})
            expert = ScriptedExpert()
            expert.reset(task, np.random.default_rng(seed + k))
            done = False
            while not done and not info.get("success", False):
                obs, _, terminated, truncated, info = env.step(expert.act(obs, info))
                done = terminated or truncated
            successes += bool(info.get("success", False))
            scenes.append({"instructions": [task.direct, *task.intention], "looks": [task.target, task.placement],
                           "objects": [kind_name(task.target), kind_name(task.placement)],
                           "scene": list(env.object_names), "frames": len(env.images) - kept})
        calibration = env.calibration()[policy.camera]
    finally:
        env.close()
    summary = {"policy": str(policy_dir), "seed": seed, "every": every, "rollouts": episodes,
               "successes": successes, "objects": kinds, "episodes": scenes}
    return _write(out, head, env, calibration, summary)


def collect_pose_frames(policy_dir: str | Path, suites: list[str], trials: int, seed: int, every: int,
                        out: str | Path, steps_per_chunk: int | None = 8, max_steps: int | None = None,
                        progress: bool = True, stand_ins: dict[str, str] | None = None) -> dict[str, Any]:
    """Roll an object_poses policy out on eval's plan (`trials` per task of `suites`, `seed`;
    at most `max_steps` control steps each, None: the task's limit) and write its labelled
    frames to `out` (safetensors, atomically) -> a summary. `stand_ins` labels an object the
    head cannot be told by a known one (diagnosis only, e.g. benchmarks/localizer_error.py's
    HRI frames: {"real hand": "hand"}; the summary records them)."""
    from intentionvla.infer.policy import CheckpointPolicy

    from .runner import RolloutSettings, make_env, parse_suites, plan_trials, run_trial

    if every < 1:
        raise ValueError(f"--every must be >= 1 control step, got {every}")
    policy = CheckpointPolicy.from_checkpoint(policy_dir)
    head = policy.engine.policy.object_poses
    if head is None:
        raise ValueError(f"{policy_dir} was built without a pose head: it has no localizer to collect frames for")
    plan = plan_trials(parse_suites(suites), trials, seed)
    stand_ins = dict(stand_ins or {})

    def object_index(pairs):
        return head.object_index([tuple(stand_ins.get(n, n) for n in pair) for pair in pairs])

    env = _KeepFrames(make_env({"cameras": (policy.camera,)}), policy.camera, every, object_index)
    successes = 0
    try:
        for spec in tqdm(plan, desc="rollouts", disable=not progress, dynamic_ncols=True):
            successes += bool(run_trial(policy, env, spec, RolloutSettings(steps_per_chunk=steps_per_chunk,
                                                                 max_steps=max_steps))["success"])
        calibration = env.calibration()[policy.camera]
    finally:
        env.close()
    summary = {"policy": str(policy_dir), "suites": list(suites), "trials": trials, "seed": seed, "every": every,
               "rollouts": len(plan), "successes": successes,
               "objects": list(head.objects), **({"stand_ins": stand_ins} if stand_ins else {})}
    return _write(out, head, env, calibration, summary)
