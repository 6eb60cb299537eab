"""Closed-loop evaluation: suites -> trials -> rollouts in IntentionSimEnv -> results dict.

Reproducibility: every trial's seed derives from (seed, suite, task, trial index) only,
the env is reset with it and the policy re-seeded with it, and every rollout runs on one
torch thread, so a fixed seed gives the same results for any number of workers.
"""
from __future__ import annotations

import datetime as _dt
import hashlib
import json
import multiprocessing as mp
import os
import platform
import time
from collections.abc import Iterable, Iterator, Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import asdict, dataclass, replace
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np
from tqdm.auto import tqdm

from intentionvla.core.atomic import atomic_path
from intentionvla.core.schema import CAMERA, CONTROL_FPS
from intentionvla.eval.execution import ActionScheduler
from intentionvla.eval.intervention import check_intervention, intervened_reply, pick_substitute
from intentionvla.eval.policy import (
    EXPERT_NAMES,
    ExpertPolicy,
    Policy,
    PolicySpec,
    checkpoint_config,
    checkpoint_policy_type,
    describe_policy,
    is_remote,
    load_policy,
    remote_metadata,
    steps_per_chunk_for,
)
from intentionvla.eval.results import EVAL_SUITES, TEST_SUITES, parse_ablation_tags, summarize_trials


@dataclass(frozen=True)
class TrialSpec:
    index: int  # position in the plan; results are reported in this order
    suite: str
    task: str
    instruction: str
    instruction_kind: str
    trial: int  # index within (suite, task)
    seed: int


@dataclass(frozen=True)
class RolloutSettings:
    steps_per_chunk: int | None = None
    temporal_ensemble: bool = False
    ensemble_decay: float = 0.01
    max_steps: int | None = None
    video_dir: str | None = None
    refresh_every: int | None = None  # fresh reasoning every K control steps (None: every chunk)
    given_reasoning: str | None = None  # every call conditions on this text, nothing decoded ("": no reasoning)
    intervene_object: str | None = None  # "distractor": the reasoning's object swapped at every call (eval.intervention)

    def scheduler(self) -> ActionScheduler:
        """A fresh chunk executor with these settings (raises on invalid ones)."""
        check_intervention(self.intervene_object)
        if self.intervene_object and self.given_reasoning is not None:
            raise ValueError("--intervene-object edits the decoded reasoning; --given-reasoning decodes none: "
                             "use one of them")
        return ActionScheduler(self.steps_per_chunk, self.temporal_ensemble, self.ensemble_decay,
                               self.refresh_every)


# ----------------------------------------------------------------------------- planning
# The test split's scene draws: seeds from 2^32 up, a range no dev trial (< 2^31), recording
# (sim.record: < 2^32) or grounding scene uses, whatever base seed a run takes.
TEST_SEED_OFFSET = 2**32


def trial_seed(seed: int, suite: str, task: str, trial: int) -> int:
    """A seed that depends only on its arguments (stable across runs and machines): 31 bits,
    plus TEST_SEED_OFFSET for a suite of the frozen test split."""
    from intentionvla.sim.tasks import list_suites, suite_split

    digest = hashlib.sha256(f"{seed}/{suite}/{task}/{trial}".encode()).digest()
    value = int.from_bytes(digest[:4], "little") & 0x7FFFFFFF
    return value + TEST_SEED_OFFSET if suite in list_suites() and suite_split(suite) == "test" else value


def parse_suites(suites: str | Sequence[str]) -> list[str]:
    """'id-direct,id-intention' or a list -> validated suite names (unknown names raise);
    `all` stands for every dev evaluation suite (results.EVAL_SUITES) and `all-test` for
    every test one (results.TEST_SUITES), each reported apart."""
    from intentionvla.sim.tasks import list_suites

    names = [s.strip() for s in (suites.split(",") if isinstance(suites, str) else suites)]
    names = [s for s in names if s]
    if not names:
        raise ValueError("no suite given")
    known = list_suites()
    unknown = [s for s in names if s not in known]
    if unknown:
        raise ValueError(f"unknown suite(s) {unknown}; choose from {', '.join(known)}")
    groups = {"all": EVAL_SUITES, "all-test": TEST_SUITES}
    expanded = [part for s in names for part in groups.get(s, (s,))]
    return list(dict.fromkeys(expanded))


def load_instructions(source: str | os.PathLike | Mapping[str, Sequence[str]]) -> dict[str, list[str]]:
    """An instruction file (YAML/JSON {task_id: [instruction, ...]}, validated by
    `sim.tasks.load_instruction_file`) or such a mapping -> {task_id: [instruction, ...]}."""
    from intentionvla.sim.tasks import load_instruction_file

    if isinstance(source, (str, os.PathLike)):
        return load_instruction_file(source)
    return {str(task): [str(i) for i in items] for task, items in source.items()}


def plan_trials(suites: Sequence[str], trials: int, seed: int,
                instructions: Mapping[str, Sequence[str]] | None = None) -> list[TrialSpec]:
    """`trials` rollouts per (suite, task), cycling through the task's instructions
    (e.g. 5 instructions x 2 rollouts for trials=10). `instructions` replaces the
    instructions of the tasks it names, in every selected suite holding them."""
    from intentionvla.sim.tasks import get_suite, suite_tasks

    if trials < 1:
        raise ValueError(f"trials must be >= 1, got {trials}")
    instructions = dict(instructions or {})
    plan: list[TrialSpec] = []
    used: set[str] = set()
    for suite in suites:
        members = set(suite_tasks(suite))
        mine = {t: list(v) for t, v in instructions.items() if t in members}
        used |= set(mine)
        per_task: dict[str, list[tuple[str, str]]] = {}
        for entry in get_suite(suite, mine or None):
            per_task.setdefault(entry.task_id, []).append((entry.instruction, entry.instruction_kind))
        for task, options in per_task.items():
            for k in range(trials):
                instruction, kind = options[k % len(options)]
                plan.append(TrialSpec(len(plan), suite, task, instruction, kind, k, trial_seed(seed, suite, task, k)))
    unused = sorted(set(instructions) - used)
    if unused:
        raise ValueError(f"instruction file names task(s) {unused} that are in none of the suites {list(suites)}")
    return plan


# ----------------------------------------------------------------------------- rollout
class Progress:
    """Partial progress of one rollout, for policies that do not finish the task yet, in
    the order a task is done: whether the target was ever grasped, the closest the gripper
    came to it (next to where it started), whether the target was ever on / in the
    placement object (the success geometry, before release and rest), and how far apart
    the two ended on the table (horizontal distance of their body frames)."""

    def __init__(self) -> None:
        self.grasped = False
        self.first_grasp: str | None = None  # the first object held between both fingers
        self.placed = False
        self.start_distance: float | None = None  # None until the env reports a target pose
        self.min_distance: float | None = None
        self._last_xy: tuple[np.ndarray, np.ndarray] | None = None  # (target, placement) at the latest update

    def update(self, obs: Mapping[str, Any], info: Mapping[str, Any]) -> None:
        self.grasped = self.grasped or bool(info.get("grasped", False))
        self.first_grasp = self.first_grasp or info.get("held_object")
        self.placed = self.placed or bool(info.get("placed", False))
        poses = info.get("object_poses", {})
        pose = poses.get(info.get("target_object"))
        if pose is not None:  # state[:3] is the gripper site position (m)
            gap = float(np.linalg.norm(np.asarray(obs["state"][:3]) - np.asarray(pose[:3])))
            self.min_distance = gap if self.min_distance is None else min(self.min_distance, gap)
            self.start_distance = gap if self.start_distance is None else self.start_distance
            place = poses.get(info.get("placement_object"))
            if place is not None:
                self._last_xy = (np.asarray(pose[:2]), np.asarray(place[:2]))

    def record(self) -> dict[str, Any]:
        """The trial record's progress fields (distances None for an env without object poses)."""
        rounded = lambda d: None if d is None else round(d, 4)
        final = None if self._last_xy is None else float(np.linalg.norm(self._last_xy[0] - self._last_xy[1]))
        return {"grasped": self.grasped, "first_grasp": self.first_grasp,
                "min_target_distance_m": rounded(self.min_distance),
                "start_target_distance_m": rounded(self.start_distance), "placed": self.placed,
                "final_placement_distance_m": rounded(final)}


def video_name(suite: str, task: str, seed: int, success: bool) -> str:
    return f"{suite}__{task}__seed{seed}__{'success' if success else 'fail'}.mp4"


def make_env(env_kwargs: Mapping[str, Any] | None = None) -> Any:
    os.environ.setdefault("MUJOCO_GL", "egl")
    from intentionvla.sim.env import IntentionSimEnv

    return IntentionSimEnv(**dict(env_kwargs or {}))


def _step_limit(task: str, settings: RolloutSettings) -> int:
    """The caller's max_steps capped by the task's time limit (where the env truncates)."""
    from intentionvla.sim.tasks import get_task

    limit = get_task(task).time_limit
    return min(settings.max_steps, limit) if settings.max_steps else limit


def _substitute(info: Mapping[str, Any], seed: int) -> str:
    from intentionvla.sim.objects import get_object

    names = info["object_names"]
    return pick_substitute(names, [get_object(n).movable for n in names], seed)


def observation_for(policy: Policy, obs: Mapping[str, Any], info: Mapping[str, Any], instruction: str) -> dict[str, Any]:
    """What the episode loop hands a policy (core.policy): its camera's frame, the state,
    the instruction and the simulator's info (which only privileged policies read)."""
    if policy.camera is not None and policy.camera not in obs["images"]:
        raise ValueError(f"the policy reads camera {policy.camera!r}; the simulator renders {sorted(obs['images'])}")
    image = obs["images"][policy.camera] if policy.camera is not None else None
    return {"image": image, "instruction": instruction, "state": obs["state"], "sim": info}


def run_trial(policy: Policy, env: Any, spec: TrialSpec, settings: RolloutSettings) -> dict[str, Any]:
    """One closed-loop rollout -> its trial record (and a video when video_dir is set).
    A failure names the trial, so it can be replayed alone."""
    try:
        return _rollout(policy, env, spec, settings)
    except Exception as exc:
        raise RuntimeError(f"trial {spec.suite}/{spec.task} #{spec.trial} (env seed {spec.seed}, "
                           f"instruction {spec.instruction!r}) failed: {type(exc).__name__}: {exc}") from exc


def _rollout(policy: Policy, env: Any, spec: TrialSpec, settings: RolloutSettings) -> dict[str, Any]:
    obs, info = env.reset(seed=spec.seed, options={"task": spec.task, "instruction": spec.instruction,
                                                    "instruction_kind": spec.instruction_kind})
    policy.reset(spec.seed)
    scene_variation = info.get("scene_variation") or {}
    substitute = _substitute(info, spec.seed) if settings.intervene_object else None
    scheduler = settings.scheduler()
    frames = [obs["images"][CAMERA]] if settings.video_dir else []
    infer_s: list[float] = []
    reasoning, decoded_first = "", ""
    success, steps = bool(info.get("success", False)), 0
    progress = Progress()
    progress.update(obs, info)
    limit = _step_limit(spec.task, settings)
    while not success and steps < limit:
        if scheduler.needs_query(steps):
            observation = {**observation_for(policy, obs, info, spec.instruction), **scheduler.request(steps)}
            if settings.given_reasoning is not None:
                observation["reasoning"] = settings.given_reasoning
            start = time.perf_counter()
            if substitute is None:
                reply = scheduler.add_reply(steps, policy.infer(observation))
            else:
                acting, decoded = intervened_reply(policy, observation, info["target_object"], substitute,
                                                   info["placement_object"])
                reply = scheduler.add_reply(steps, acting)
                decoded_first = decoded_first or decoded
            infer_s.append(time.perf_counter() - start)
            reasoning = reasoning or reply["reasoning"]
        obs, _, terminated, truncated, info = env.step(scheduler.action(steps, obs["state"][:3]))
        steps += 1
        success = bool(info.get("success", False))
        progress.update(obs, info)
        if settings.video_dir:
            frames.append(obs["images"][CAMERA])
        if terminated or truncated:
            break
    if settings.video_dir:
        from intentionvla.core.video import write_mp4

        write_mp4(Path(settings.video_dir) / video_name(spec.suite, spec.task, spec.seed, success),
                  np.stack(frames), fps=CONTROL_FPS)
    return {
        **{k: v for k, v in asdict(spec).items() if k != "index"},
        "success": success,
        "steps": steps,
        "inference_calls": len(infer_s),
        "fresh_reasonings": scheduler.fresh_reasonings,
        "mean_inference_s": float(np.mean(infer_s)) if infer_s else 0.0,
        "reasoning": reasoning,
        **progress.record(),
        "final_state": [round(float(x), 6) for x in obs["state"]],  # (7,) end-effector pose, for audits
        **({"scene_variation": scene_variation} if scene_variation else {}),
        **({"intervention": {"kind": settings.intervene_object, "substitute": substitute,
                             "decoded": decoded_first}} if substitute else {}),
    }


# ----------------------------------------------------------------------------- workers
_WORKER: dict[str, Any] = {}


def _worker_init(policy_spec: PolicySpec, settings: RolloutSettings, env_kwargs: Mapping[str, Any] | None) -> None:
    import torch

    torch.set_num_threads(1)
    try:
        _WORKER.update(policy=load_policy(policy_spec), env=make_env(env_kwargs), settings=settings)
    except Exception as exc:  # noqa: BLE001 - raised from _worker_run: a failing initializer would respawn forever
        _WORKER["error"] = exc


def _worker_run(spec: TrialSpec) -> tuple[int, dict[str, Any]]:
    if "error" in _WORKER:
        raise _WORKER["error"]
    return spec.index, run_trial(_WORKER["policy"], _WORKER["env"], spec, _WORKER["settings"])


def _run_in_process(policy_spec: PolicySpec, plan: list[TrialSpec], settings: RolloutSettings,
                    env_kwargs: Mapping[str, Any] | None) -> Iterator[tuple[int, dict[str, Any]]]:
    import torch

    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # same numerics as a worker process
    try:
        policy, env = load_policy(policy_spec), make_env(env_kwargs)
        try:
            for spec in plan:
                yield spec.index, run_trial(policy, env, spec, settings)
        finally:
            env.close()
            if hasattr(policy, "close"):  # a server's connection slot
                policy.close()
    finally:
        torch.set_num_threads(threads)


def _run_in_pool(policy_spec: PolicySpec, plan: list[TrialSpec], settings: RolloutSettings,
                 env_kwargs: Mapping[str, Any] | None, workers: int) -> Iterator[tuple[int, dict[str, Any]]]:
    """Spawned worker processes, each with its own policy and env. A worker that dies
    (e.g. a crash in native code) raises BrokenProcessPool instead of hanging."""
    ctx = mp.get_context("spawn")
    from intentionvla.core.workers import init_watched  # workers end with this process, however it ends

    with ProcessPoolExecutor(workers, mp_context=ctx, initializer=init_watched,
                             initargs=(os.getpid(), _worker_init, policy_spec, settings, env_kwargs)) as pool:
        futures = [pool.submit(_worker_run, spec) for spec in plan]
        try:
            for future in as_completed(futures):
                yield future.result()
        finally:
            for future in futures:
                future.cancel()


# ----------------------------------------------------------------------------- resume
class TrialLog:
    """Finished trial records appended as JSON lines, so a crashed run resumes.

    A record is reused only when its run fingerprint (policy, settings, seed) and its
    trial identity (suite, task, trial, seed, instruction) match.
    """

    def __init__(self, path: str | os.PathLike | None, fingerprint: str) -> None:
        self.path = Path(path) if path else None
        self.fingerprint = fingerprint
        self.done: dict[tuple, dict[str, Any]] = {}
        if self.path and self.path.is_file():
            kept = []
            for line in self.path.read_text().splitlines():
                try:
                    rec = json.loads(line)
                except json.JSONDecodeError:
                    continue  # a line cut short by a crash
                kept.append(line)
                if rec.pop("_fingerprint", None) == fingerprint:
                    self.done[self._key(rec)] = rec
            with atomic_path(self.path) as tmp:  # drop lines torn by a crash
                tmp.write_text("".join(f"{line}\n" for line in kept))

    @staticmethod
    def _key(rec: Mapping[str, Any]) -> tuple:
        return rec["suite"], rec["task"], rec["trial"], rec["seed"], rec["instruction"]

    def lookup(self, spec: TrialSpec) -> dict[str, Any] | None:
        return self.done.get(self._key(asdict(spec)))

    def append(self, rec: dict[str, Any]) -> None:
        if self.path is None:
            return
        self.path.parent.mkdir(parents=True, exist_ok=True)
        with self.path.open("a") as f:
            f.write(json.dumps({**rec, "_fingerprint": self.fingerprint}) + "\n")
            f.flush()
            os.fsync(f.fileno())


# ----------------------------------------------------------------------------- config
def _version(package: str) -> str | None:
    try:
        return metadata.version(package)
    except metadata.PackageNotFoundError:
        return None


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def environment_info() -> dict[str, Any]:
    return {
        "versions": {
            "intentionvla": _version("intentionvla"),
            "torch": _version("torch"),
            "transformers": _version("transformers"),
            "mujoco": _version("mujoco"),
            "numpy": _version("numpy"),
            "python": platform.python_version(),
        },
        "hardware": {"cpu": _cpu_model(), "cores": os.cpu_count(), "platform": platform.platform(),
                     "torch_threads_per_worker": 1},
    }


# ----------------------------------------------------------------------------- evaluate
def run_plan(policy: PolicySpec, plan: list[TrialSpec], settings: RolloutSettings, workers: int = 1,
             env_kwargs: Mapping[str, Any] | None = None, log: TrialLog | None = None,
             progress: bool = True) -> list[dict[str, Any]]:
    """Trial records in plan order; trials already in `log` are not run again."""
    records = {spec.index: rec for spec in plan if log and (rec := log.lookup(spec)) is not None}
    todo = [spec for spec in plan if spec.index not in records]
    if todo:
        workers = min(workers, len(todo))
        runs = (_run_in_process(policy, todo, settings, env_kwargs) if workers == 1
                else _run_in_pool(policy, todo, settings, env_kwargs, workers))
        with tqdm(total=len(plan), initial=len(records), desc="eval", unit="trial", disable=not progress) as bar:
            for index, rec in runs:
                records[index] = rec
                if log:
                    log.append(rec)
                bar.update(1)
                bar.set_postfix(success=f"{np.mean([r['success'] for r in records.values()]):.2f}")
    return [records[spec.index] for spec in plan]


def evaluate(
    policy: PolicySpec,
    suites: str | Sequence[str],
    trials: int,
    seed: int = 0,
    workers: int = 1,
    instructions: str | os.PathLike | Mapping[str, Sequence[str]] | None = None,
    video_dir: str | os.PathLike | None = None,
    steps_per_chunk: int | None = None,
    temporal_ensemble: bool = False,
    max_steps: int | None = None,
    *,
    ensemble_decay: float = 0.01,
    refresh_every: int | None = None,
    given_reasoning: str | None = None,
    intervene_object: str | None = None,
    label: str | None = None,
    ablation: str | Iterable[str] | None = None,
    env_kwargs: Mapping[str, Any] | None = None,
    resume_log: str | os.PathLike | None = None,
    progress: bool = True,
    objects: str | os.PathLike | None = None,
    tasks: str | os.PathLike | None = None,
    randomize: str | Sequence[str] | None = None,
) -> dict[str, Any]:
    """Run `trials` rollouts per task of each suite; return the results dict (results.py).

    policy: a checkpoint folder, "expert" (the scripted expert), a policy server's ws://
    address (the same episodes through the network) or a picklable factory.
    instructions: an instruction file (or {task_id: [instruction, ...]}) replacing the
    suites' instructions for the tasks it names.
    steps_per_chunk: actions executed per policy call (None: what the checkpoint or the
    server recommends, else the whole chunk; with temporal_ensemble: 1; the results'
    config names the source, `steps_per_chunk_from`: policy.steps_per_chunk_for).
    max_steps: step limit per rollout (None, and at most: the task's time limit).
    refresh_every: fresh reasoning every K control steps, the last one reused in between
    (None: every chunk). given_reasoning: every call conditions on
    this reasoning text instead of decoding one ("": none; what the reasoning adds).
    ablation: report tags (results.ABLATION_TAGS); default: the checkpoint's
    config.json `extra.ablation` if the trainer wrote one.
    resume_log: a JSON-lines file of finished trials; an interrupted run restarts there.
    intervene_object: "distractor" swaps the object the decoded reasoning sends the arm to
    for a distractor of the scene at every call (eval.intervention); the results gain
    `followed_rate`, the share of rollouts whose first grasp is that distractor.
    objects, tasks: your own objects / tasks files (sim.catalog_files; the run's files when
    None); the results record each file's sha256. randomize: scene factors drawn per trial
    from its seed (sim.variation.FACTORS: "lighting,texture,camera"), recorded per trial.
    """
    from intentionvla.sim.catalog_files import catalog_digests, use_catalog_files
    from intentionvla.sim.variation import parse_factors

    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    if max_steps is not None and max_steps < 1:
        raise ValueError(f"max_steps must be >= 1, got {max_steps}")
    is_path = isinstance(policy, (str, os.PathLike)) and not is_remote(policy)
    if is_path and str(policy) not in EXPERT_NAMES and not Path(policy).is_dir():
        raise FileNotFoundError(f"policy checkpoint folder not found: {policy} (or use 'expert' or a ws:// address)")
    settings = RolloutSettings(steps_per_chunk, temporal_ensemble, ensemble_decay, max_steps,
                               str(video_dir) if video_dir else None, refresh_every, given_reasoning,
                               intervene_object)
    settings.scheduler()  # validates the settings
    if objects is not None or tasks is not None:
        use_catalog_files(objects, tasks)
    factors = parse_factors(randomize)
    env_kwargs = {**dict(env_kwargs or {}), **({"randomize": factors} if factors else {})}
    suite_names = parse_suites(suites)
    ckpt = checkpoint_config(policy) if is_path else {}
    extra = ckpt.get("extra") if isinstance(ckpt.get("extra"), dict) else {}
    ablation_tags = parse_ablation_tags(ablation if ablation is not None else extra.get("ablation"))
    plan = plan_trials(suite_names, trials, seed, load_instructions(instructions) if instructions else None)

    served = remote_metadata(policy) if is_remote(policy) else None  # what the server says it serves
    steps_per_chunk, steps_from = steps_per_chunk_for(policy, steps_per_chunk, temporal_ensemble, served)
    settings = replace(settings, steps_per_chunk=steps_per_chunk)
    identity = {"policy": describe_policy(policy), "checkpoint": _checkpoint_stamp(policy), **asdict(settings),
                "env": dict(env_kwargs or {}), "served": served}
    if catalog_digests():  # runs on the packaged catalog keep their fingerprint (and resume logs)
        identity["catalog_files"] = catalog_digests()
    identity.pop("video_dir")
    for option in ("given_reasoning", "intervene_object"):  # runs before the option keep their fingerprint (and resume logs)
        if identity[option] is None:
            identity.pop(option)
    fingerprint = hashlib.sha256(json.dumps(identity, sort_keys=True, default=str).encode()).hexdigest()
    records = run_plan(policy, plan, settings, workers, env_kwargs, TrialLog(resume_log, fingerprint), progress)

    name, policy_type = _policy_identity(policy)
    if served is not None:
        policy_type = str(served.get("policy_type", policy_type))
    config = {
        "label": label or (policy_type if policy_type != "unknown" else name),
        "policy": describe_policy(policy),
        "policy_name": name,
        "policy_type": policy_type,
        "policy_config": ckpt.get("policy"),
        "ablation": ablation_tags,
        "suites": suite_names,
        "trials": trials,
        "seed": seed,
        "workers": workers,
        "instructions": None if instructions is None else
        str(instructions) if isinstance(instructions, (str, os.PathLike)) else "inline",
        "steps_per_chunk": steps_per_chunk,
        "steps_per_chunk_from": steps_from,
        "refresh_every": refresh_every,
        "given_reasoning": given_reasoning,
        "intervene_object": intervene_object,
        "temporal_ensemble": temporal_ensemble,
        "ensemble_decay": ensemble_decay if temporal_ensemble else None,
        "max_steps": max_steps,
        "step_limits": {spec.task: _step_limit(spec.task, settings) for spec in plan},
        "env_kwargs": dict(env_kwargs or {}),
        "randomize": list(factors),
        "catalog_files": catalog_digests(),
        "video_dir": settings.video_dir,
        **environment_info(),
        "date": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
    }
    return {"suites": summarize_trials(records), "config": config, "trials": records}


def _checkpoint_stamp(spec: PolicySpec) -> list[tuple[str, int, int]]:
    """(name, size, mtime) of a checkpoint's top-level files: a retrained policy at the same
    path does not reuse the resume log of the old one."""
    if not isinstance(spec, (str, os.PathLike)) or is_remote(spec) or not Path(spec).is_dir():
        return []
    return sorted((f.name, f.stat().st_size, f.stat().st_mtime_ns) for f in Path(spec).iterdir() if f.is_file())


def _policy_identity(spec: PolicySpec) -> tuple[str, str]:
    """(name, policy_type) without loading weights."""
    if isinstance(spec, (str, os.PathLike)):
        if str(spec) in EXPERT_NAMES:
            return ExpertPolicy.name, ExpertPolicy.policy_type
        if is_remote(spec):
            return str(spec), "remote"
        return Path(spec).name, checkpoint_policy_type(spec)
    return getattr(spec, "__name__", "policy"), getattr(spec, "policy_type", "unknown")
