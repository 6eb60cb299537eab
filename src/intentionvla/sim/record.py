"""Record scripted-expert demonstrations into a LeRobot v3.0 dataset.

Each task of the suite gets `episodes_per_task` slots; slot k uses the task's suite
instructions round-robin (instruction = entries[k % len(entries)]). A slot's episode is
identified by the key JSON [task_id, instruction, k, base_seed]: a re-run into the same
folder skips recorded slots (resume after a crash) and records only what is missing.
Only successful episodes are kept: a failed attempt is retried with the next derived seed,
at most MAX_ATTEMPTS times per slot. Seeds derive from (base seed, task, instruction,
slot, attempt) alone, so the dataset does not depend on `workers` or on resuming.

Workers are spawned processes that each build their own environment and expert; the
parent process alone writes the dataset (in slot order).
"""
from __future__ import annotations

import json
import multiprocessing
import os
import time
import zlib
from collections import defaultdict
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from intentionvla.core.schema import CAMERA, CONTROL_FPS, IMAGE_SIZE, OBJECT_VOCABULARY, ROBOT_FEATURES, FeatureSpec
from intentionvla.data.lerobot_v3 import LeRobotV3Writer
from intentionvla.sim.tasks import SuiteEntry, get_suite, load_instruction_file, suite_split

MAX_ATTEMPTS = 5
SIM_VERSION = 2  # 2: orientation deltas relative to the commanded orientation (sim/robot.py)
MAX_OBJECTS = ROBOT_FEATURES["observation.gt_boxes"].shape[0]  # gt_boxes rows (6)


def sim_features() -> dict[str, FeatureSpec]:
    """What a simulator recording stores per frame: the robot features plus the
    privileged object poses (observation.environment_state, LeRobot's name for it)."""
    from intentionvla.sim.env import ENVIRONMENT_STATE_NAMES

    state = FeatureSpec("float32", (len(ENVIRONMENT_STATE_NAMES),), list(ENVIRONMENT_STATE_NAMES))
    return {**ROBOT_FEATURES, "observation.environment_state": state}


@dataclass(frozen=True)
class Demonstrator:
    """How the recorded demonstrations are made, beyond the suite and seeds: the scripted
    expert's variation ("none" | "random", sim/expert.py), the std (m) of noise injected into the executed
    position deltas (DART; 0 = none), and the objects' appearances ("fixed" | "varied")."""

    variation: str = "none"
    action_noise: float = 0.0
    appearances: str = "fixed"

    def __post_init__(self) -> None:
        from intentionvla.sim.objects import APPEARANCES

        if self.appearances not in APPEARANCES:
            raise ValueError(f"appearances must be one of {list(APPEARANCES)}, got {self.appearances!r}")
        if not (np.isfinite(self.action_noise) and 0 <= self.action_noise <= 0.02):
            raise ValueError(f"action_noise must be in [0, 0.02] m, got {self.action_noise}")
        self.expert()  # the expert checks its variation

    def expert(self):
        from intentionvla.sim.expert import ScriptedExpert

        return ScriptedExpert(variation=self.variation)


def sim_source(demonstrator: Demonstrator) -> dict:
    """The dataset's `source` entry in info.json: which simulator and expert made it, and
    the objects an instruction in it may name (every evaluation suite's: a policy trained
    on it decodes its reasoning under this vocabulary, in eval and on the server alike).
    Settings at their defaults are left out, so older datasets keep their source; user
    object / task files (sim.catalog_files) are recorded with their sha256."""
    from intentionvla.sim.catalog_files import catalog_digests
    from intentionvla.sim.expert import EXPERT_VERSION
    from intentionvla.sim.objects import catalog_names

    d = demonstrator
    return {"simulator": "intentionvla-sim", "sim_version": SIM_VERSION,
            "expert": {"version": EXPERT_VERSION, "variation": d.variation,
                       **({"action_noise": d.action_noise} if d.action_noise else {})},
            **({"appearances": d.appearances} if d.appearances != "fixed" else {}),
            **({"catalog_files": catalog_digests()} if catalog_digests() else {}),
            OBJECT_VOCABULARY: catalog_names()}


def perturb(action: np.ndarray, noise: float, rng: np.random.Generator) -> np.ndarray:
    """The executed action of a noise-injected demonstration (DART): Gaussian noise of
    std `noise` m on the position deltas and 10 * `noise` rad on the yaw delta."""
    out = np.asarray(action, dtype=np.float64).copy()
    out[:3] += rng.normal(0.0, noise, 3)
    out[5] += rng.normal(0.0, 10.0 * noise)
    return out


@dataclass(frozen=True)
class Job:
    """One dataset slot: task, instruction and slot number k under a base seed."""

    task_id: str
    instruction: str
    instruction_kind: str
    slot: int
    base_seed: int

    @property
    def key(self) -> str:
        return json.dumps([self.task_id, self.instruction, self.slot, self.base_seed])

    def seed(self, attempt: int) -> int:
        """Deterministic episode seed for (base seed, task, instruction, slot, attempt)."""
        words = [self.base_seed, zlib.crc32(self.task_id.encode()), zlib.crc32(self.instruction.encode()),
                 self.slot, attempt]
        return int(np.random.SeedSequence(words).generate_state(1)[0])


def plan_jobs(entries: Sequence[SuiteEntry], episodes_per_task: int, base_seed: int) -> list[Job]:
    """Slots for every task of `entries`, instructions taken round-robin."""
    by_task: dict[str, list[SuiteEntry]] = defaultdict(list)
    for entry in entries:
        by_task[entry.task_id].append(entry)
    return [
        Job(task, items[k % len(items)].instruction, items[k % len(items)].instruction_kind, k, base_seed)
        for task, items in by_task.items() for k in range(episodes_per_task)
    ]


# -- one episode (runs in a worker, or in the parent when workers=1) ----------------------
_WORKER: dict[str, Any] = {}


def _init_worker(cameras: tuple[str, ...], image_size: int, demonstrator: Demonstrator, pool: bool = False) -> None:
    import signal

    from intentionvla.sim.env import IntentionSimEnv

    if pool:  # Ctrl-C is the parent's to handle (one clean error line, resumable); workers just stop
        signal.signal(signal.SIGINT, signal.SIG_IGN)
    _WORKER["env"] = IntentionSimEnv(cameras=cameras, image_size=image_size, gt_boxes=True,
                                     appearances=demonstrator.appearances)
    _WORKER["expert"] = demonstrator.expert()
    _WORKER["action_noise"] = demonstrator.action_noise


def _boxes_array(boxes: Mapping[str, np.ndarray], names: Sequence[str]) -> np.ndarray:
    """(MAX_OBJECTS, 4) float32 xyxy rows in `names` order, NaN padded."""
    out = np.full((MAX_OBJECTS, 4), np.nan, dtype=np.float32)
    for row, name in enumerate(names):
        out[row] = boxes.get(name, np.full(4, np.nan))
    return out


def _rollout(job: Job, seed: int) -> dict | None:
    """Run the expert on one seed; the episode as writer input if it succeeded, else None."""
    from intentionvla.sim.env import ACTION_HIGH, ACTION_LOW

    env, expert = _WORKER["env"], _WORKER["expert"]
    obs, info = env.reset(seed=seed, options={"task": job.task_id, "instruction": job.instruction,
                                              "instruction_kind": job.instruction_kind})
    expert.reset(env.task, np.random.default_rng(seed))
    noise, noise_rng = _WORKER.get("action_noise", 0.0), np.random.default_rng([seed, 1])
    names = list(info["object_names"])
    if len(names) > MAX_OBJECTS:
        raise ValueError(f"task {job.task_id} has {len(names)} objects; the dataset stores at most {MAX_OBJECTS}")
    meta = {
        "task_id": job.task_id, "instruction": job.instruction, "instruction_kind": info["instruction_kind"],
        "target_object": info["target_object"], "placement_object": info["placement_object"],
        "object_names": names, "calibration": info["calibration"], "seed": seed,
    }
    images: dict[str, list[np.ndarray]] = {cam: [] for cam in obs["images"]}
    cols: dict[str, list[np.ndarray]] = {k: [] for k in sim_features()}
    while True:
        action = expert.act(obs, info)
        executed = perturb(action, noise, noise_rng) if noise else action
        next_obs, _, terminated, truncated, next_info = env.step(executed)
        for cam, image in obs["images"].items():
            images[cam].append(image)
        cols["observation.state"].append(obs["state"])
        cols["observation.joints"].append(obs["joints"])
        # the label: what the expert commanded, within the arm's limits (without injected
        # noise, exactly what the arm executed)
        cols["action"].append(np.clip(action, ACTION_LOW, ACTION_HIGH).astype(np.float32) if noise
                              else next_info["applied_action"])
        cols["observation.gt_boxes"].append(_boxes_array(info["gt_boxes"], names))
        cols["observation.environment_state"].append(info["environment_state"])
        obs, info = next_obs, next_info
        if terminated or truncated:
            break
    if not info["success"]:
        return None
    return {
        "frames": {k: np.stack(v) for k, v in cols.items()},
        "videos": {cam: np.stack(v) for cam, v in images.items()},
        "meta": meta,
    }


def _record_job(job: Job) -> tuple[Job, dict | None, int]:
    """(job, episode or None when every attempt failed, attempts used)."""
    for attempt in range(MAX_ATTEMPTS):
        episode = _rollout(job, job.seed(attempt))
        if episode is not None:
            return job, episode, attempt + 1
    return job, None, MAX_ATTEMPTS


def _results(jobs: list[Job], workers: int, cameras: tuple[str, ...], image_size: int,
             demonstrator: Demonstrator) -> Iterator[tuple[Job, dict | None, int]]:
    if workers <= 1:
        _init_worker(cameras, image_size, demonstrator)
        try:
            yield from map(_record_job, jobs)
        finally:
            _WORKER.pop("env").close()
        return
    ctx = multiprocessing.get_context("spawn")
    initargs = (cameras, image_size, demonstrator, True)
    with ctx.Pool(workers, initializer=_init_worker, initargs=initargs) as pool:
        yield from pool.imap(_record_job, jobs)  # ordered: the dataset does not depend on workers


def record_dataset(
    suite: str,
    episodes_per_task: int,
    out: str | os.PathLike,
    seed: int = 0,
    workers: int = 1,
    tasks: Sequence[str] | None = None,
    image_size: int = IMAGE_SIZE,
    instructions: Mapping[str, list[str]] | str | os.PathLike | None = None,
    cameras: Sequence[str] = (CAMERA,),
    variation: str = "none",
    action_noise: float = 0.0,
    appearances: str = "fixed",
) -> dict:
    """Record successful expert episodes of `suite` into a LeRobot v3.0 dataset at `out`.

    tasks: restrict to these task ids of the suite; instructions: {task_id: [instruction]}
    or an instruction file (YAML/JSON) replacing the suite's instructions; variation: the
    scripted expert's ("none" or "random", see sim/expert.py); action_noise: std (m) of the
    noise injected into the executed position deltas (DART: the demonstrations then visit
    states off the expert's path and label them with the expert's correction; 0 = none);
    appearances: "varied" gives an object with several appearances in objects.yaml (the
    hand) a random one per episode (the episode's seed decides it: IntentionSimEnv), "fixed"
    (default) always its first.
    Resumes an existing
    dataset at `out` (made by the same simulator and expert version). Returns a summary dict (counts, per-task attempts, time).
    """
    if episodes_per_task < 1:
        raise ValueError(f"episodes_per_task must be at least 1, got {episodes_per_task}")
    if workers < 1:
        raise ValueError(f"workers must be at least 1, got {workers}")
    demonstrator = Demonstrator(variation, float(action_noise), appearances)  # checks them all
    if suite_split(suite) == "test":
        raise ValueError(f"suite '{suite}' belongs to the frozen test split: no training data is recorded "
                         "from it (docs/evaluation.md); record a dev suite such as 'train'")
    if isinstance(instructions, str | os.PathLike):
        instructions = load_instruction_file(instructions)
    entries = get_suite(suite, instructions)
    if tasks is not None:
        suite_ids = {e.task_id for e in entries}
        unknown = sorted(set(tasks) - suite_ids)
        if unknown:
            raise ValueError(f"tasks {unknown} are not in suite '{suite}' (its tasks: {', '.join(sorted(suite_ids))})")
        entries = [e for e in entries if e.task_id in set(tasks)]
    start = time.perf_counter()
    jobs = plan_jobs(entries, episodes_per_task, seed)
    cameras = tuple(cameras)
    per_task: dict[str, dict[str, int]] = defaultdict(lambda: {"recorded": 0, "attempts": 0, "failed": 0})
    failed: list[str] = []
    with LeRobotV3Writer(Path(out), fps=CONTROL_FPS, cameras=cameras, image_shape=(image_size, image_size),
                         features=sim_features(), source=sim_source(demonstrator)) as writer:
        pending = [j for j in jobs if not writer.has_episode(j.key)]
        skipped = len(jobs) - len(pending)
        bar = tqdm(total=len(pending), desc=f"record {suite}", unit="ep", disable=not pending)
        for job, episode, attempts in _results(pending, workers, cameras, image_size, demonstrator):
            stats = per_task[job.task_id]
            stats["attempts"] += attempts
            if episode is None:
                stats["failed"] += 1
                failed.append(job.key)
            else:
                writer.add_episode(episode["frames"], episode["videos"], episode["meta"], key=job.key)
                stats["recorded"] += 1
            bar.update(1)
        bar.close()
        info = writer.finalize() if writer.num_episodes else {}
    return {
        "out": str(out),
        "suite": suite,
        "episodes": info.get("total_episodes", 0),
        "frames": info.get("total_frames", 0),
        "recorded": sum(s["recorded"] for s in per_task.values()),
        "skipped": skipped,
        "failed": failed,
        "per_task": {t: {**s, "expert_success_rate": s["recorded"] / s["attempts"] if s["attempts"] else None}
                     for t, s in per_task.items()},
        "seconds": round(time.perf_counter() - start, 2),
    }
