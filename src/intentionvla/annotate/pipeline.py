"""The annotation pipeline: four decoupled modules run concurrently over a dataset.

Modules (each ``run(episode) -> JSON-able dict`` of per-frame results):
``intention`` (reasoner chain, per episode), ``ee`` (end-effector projection),
``objects`` (target box + repair), ``motion`` (delta tokens + compact reasoning).

Every (module, episode) result is written atomically to
``<dataset>/annotations/cache/<module>/episode_XXXXXX.json`` together with a fingerprint
of the module's settings, so an interrupted run resumes where it stopped and a changed
setting recomputes only that module. The sidecar ``annotations/reasoning.parquet`` (one
row per frame) and ``annotations/provenance.json`` are assembled from the caches at the
end, written to a temporary file and renamed: a frame is never duplicated or dropped.
"""
from __future__ import annotations

import json
import subprocess
import threading
import time
from concurrent.futures import FIRST_EXCEPTION, ThreadPoolExecutor, wait
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import pyarrow as pa

from intentionvla.core.atomic import write_json, write_parquet
from intentionvla.core.schema import CAMERA
from intentionvla.core.grammar import humanize

from .spatial import Detector, SimDetector, project_end_effector, parse_calibration, repair_boxes
from .intention import Reasoner, TaskContext, TemplateReasoner
from .motion import DeltaBins, compact_reasoning, episode_deltas, gripper_signal, hindsight_poses

SIDECAR = "reasoning.parquet"
PROVENANCE = "provenance.json"
BINS = "delta_bins.json"
MODULES = ("intention", "ee", "objects", "motion")


class Dataset(Protocol):
    """The reader interface annotate needs (``intentionvla.data.LeRobotV3Dataset``)."""

    num_episodes: int

    def episode_meta(self, e: int) -> dict: ...

    def episode_frames(self, e: int) -> dict[str, np.ndarray]: ...

    def episode_video(self, e: int, camera: str) -> np.ndarray: ...


class ThreadLocalReader:
    """One ``LeRobotV3Dataset`` per thread: the reader keeps the last decoded episode and
    is not thread-safe, but opening one is cheap (metadata only)."""

    def __init__(self, root: str | Path):
        from intentionvla.data.lerobot_v3 import LeRobotV3Dataset

        self.root, self._cls, self._local = Path(root), LeRobotV3Dataset, threading.local()
        self.num_episodes = self._reader().num_episodes

    def _reader(self):
        if getattr(self._local, "reader", None) is None:
            self._local.reader = self._cls(self.root)
        return self._local.reader

    def episode_meta(self, e: int) -> dict:
        return self._reader().episode_meta(e)

    def episode_frames(self, e: int) -> dict[str, np.ndarray]:
        return self._reader().episode_frames(e)

    def episode_video(self, e: int, camera: str) -> np.ndarray:
        return self._reader().episode_video(e, camera)


class LockedDataset:
    """Serialises access to a reader of unknown thread safety."""

    def __init__(self, dataset: Dataset):
        self.dataset, self._lock = dataset, threading.Lock()
        self.num_episodes = dataset.num_episodes

    def episode_meta(self, e: int) -> dict:
        with self._lock:
            return self.dataset.episode_meta(e)

    def episode_frames(self, e: int) -> dict[str, np.ndarray]:
        with self._lock:
            return self.dataset.episode_frames(e)

    def episode_video(self, e: int, camera: str) -> np.ndarray:
        with self._lock:
            return self.dataset.episode_video(e, camera)


def open_dataset(root: str | Path) -> ThreadLocalReader:
    """A thread-safe reader of the LeRobot v3.0 dataset at ``root``."""
    root = Path(root)
    if not (root / "meta" / "info.json").is_file():
        raise FileNotFoundError(f"{root} is not a LeRobot v3.0 dataset (no meta/info.json)")
    return ThreadLocalReader(root)


class EpisodeData:
    """Lazy, thread-safe view of one episode shared by the modules working on it."""

    def __init__(self, dataset: Dataset, index: int, camera: str):
        self.dataset, self.index, self.camera = dataset, index, camera
        self._lock = threading.Lock()
        self._cache: dict[str, Any] = {}

    def _get(self, key: str, load) -> Any:
        with self._lock:
            if key not in self._cache:
                self._cache[key] = load()
            return self._cache[key]

    def meta(self) -> dict:
        return self._get("meta", lambda: self.dataset.episode_meta(self.index))

    def frames(self) -> dict[str, np.ndarray]:
        return self._get("frames", lambda: self.dataset.episode_frames(self.index))

    def video(self) -> np.ndarray:
        """(T, H, W, 3) uint8 frames of the annotated camera."""
        return self._get("video", lambda: self.dataset.episode_video(self.index, self.camera))

    def first_image(self) -> np.ndarray:
        return self.video()[0]

    def state(self) -> np.ndarray:
        frames = self.frames()
        if "observation.state" not in frames:
            raise ValueError("dataset has no observation.state (end-effector pose + gripper)")
        state = np.asarray(frames["observation.state"], dtype=np.float64)
        if state.ndim != 2 or state.shape[1] < 7:
            raise ValueError(f"observation.state must be (T, 7) [x y z roll pitch yaw gripper], got {state.shape}")
        return state

    def num_frames(self) -> int:
        return len(self.state())

    def calibration(self) -> dict:
        return parse_calibration(self.meta().get("calibration") or "{}", self.camera)


# ----------------------------------------------------------------------------- modules


class IntentionModule:
    name = "intention"

    def __init__(self, reasoner: Reasoner):
        self.reasoner = reasoner

    def fingerprint(self) -> str:
        return f"{self.reasoner.name}|{self.reasoner.prompt_version}"

    def run(self, ep: EpisodeData) -> dict:
        image = None if isinstance(self.reasoner, TemplateReasoner) else ep.first_image()
        ctx = TaskContext.from_meta(ep.meta(), image=image)
        return {"chain": self.reasoner.reason(ctx).to_json(), "instruction": ctx.instruction}


class EndEffectorModule:
    name = "ee"

    def fingerprint(self) -> str:
        return "ee_v1"

    def run(self, ep: EpisodeData) -> dict:
        uv, in_view = project_end_effector(ep.state()[:, :3], ep.calibration())
        return {"ee_uv": uv.tolist(), "in_view": in_view.tolist()}


class ObjectModule:
    name = "objects"

    def __init__(self, detector: Detector, max_jump: float = 0.25):
        self.detector, self.max_jump = detector, max_jump

    def fingerprint(self) -> str:  # v2: the placement's boxes too
        return f"{self.detector.name}|{getattr(self.detector, 'path', '')}|jump={self.max_jump}|v2"

    def run(self, ep: EpisodeData) -> dict:
        """The target's and the placement's boxes per frame, each detected by its name and
        repaired (interpolated where missing)."""
        meta, calib = ep.meta(), ep.calibration()
        out = {}
        for role in ("target", "placement"):
            name = str(meta[f"{role}_object"])
            raw = self.detector.detect(ep, humanize(name), name)
            if len(raw) != ep.num_frames():
                raise ValueError(f"detector returned {len(raw)} {role} boxes for {ep.num_frames()} frames")
            boxes, interpolated = repair_boxes(raw, calib["width"], calib["height"], max_jump=self.max_jump)
            out[role] = {"name": humanize(name), "boxes": boxes.tolist(), "interpolated": interpolated.tolist()}
        return {"target": out["target"]["name"], "boxes": out["target"]["boxes"],
                "interpolated": out["target"]["interpolated"], "placement": out["placement"]}


class MotionModule:
    name = "motion"

    def __init__(self, bins: DeltaBins, horizon: int = 5, dead_zone: float = 0.01):
        self.bins, self.horizon, self.dead_zone = bins, horizon, dead_zone

    def fingerprint(self) -> str:  # v2: the objects' hindsight poses too
        return f"bins={self.bins.fingerprint()}|h={self.horizon}|dz={self.dead_zone}|v2"

    def run(self, ep: EpisodeData) -> dict:
        state, meta, action = ep.state(), ep.meta(), ep.frames().get("action")
        tokens = self.bins.encode(episode_deltas(state, action))
        gripper = gripper_signal(state, action)
        texts, grasped = compact_reasoning(
            state[:, :3], gripper, humanize(meta["target_object"]),
            humanize(meta["placement_object"]), self.horizon, self.dead_zone)
        poses = hindsight_poses(state, gripper)  # (T, 10), NaN where the episode does not tell
        return {"delta_tokens": tokens.tolist(), "compact": texts, "grasped": grasped.tolist(),
                "object_poses": [[None if np.isnan(v) else float(v) for v in row] for row in poses]}


# ----------------------------------------------------------------------------- pipeline


@dataclass
class AnnotateResult:
    summary: dict
    sidecar: Path
    provenance: Path


@dataclass
class AnnotationPipeline:
    """Annotates ``dataset`` (a reader) whose files live under ``root``."""

    root: Path
    dataset: Dataset
    reasoner: Reasoner = field(default_factory=TemplateReasoner)
    detector: Detector = field(default_factory=SimDetector)
    camera: str = CAMERA
    workers: int = 4
    horizon: int = 5
    dead_zone: float = 0.01
    max_jump: float = 0.25
    progress: bool = True

    def __post_init__(self) -> None:
        self.root = Path(self.root)
        if not isinstance(self.dataset, (ThreadLocalReader, LockedDataset)):
            self.dataset = LockedDataset(self.dataset)

    @property
    def out_dir(self) -> Path:
        return Path(self.root) / "annotations"

    def cache_path(self, module: str, e: int) -> Path:
        return self.out_dir / "cache" / module / f"episode_{e:06d}.json"

    # -- bins: fitted once from the whole dataset, then reused (resume stays consistent)
    def delta_bins(self) -> DeltaBins:
        path = self.out_dir / BINS
        if path.is_file():
            return DeltaBins.from_json(json.loads(path.read_text()))
        deltas = []
        for e in range(self.dataset.num_episodes):
            frames = self.dataset.episode_frames(e)
            deltas.append(episode_deltas(np.asarray(frames["observation.state"]), frames.get("action")))
        bins = DeltaBins.fit(np.concatenate(deltas))
        write_json(path, bins.to_json())
        return bins

    def modules(self) -> list:
        return [IntentionModule(self.reasoner), EndEffectorModule(),
                ObjectModule(self.detector, self.max_jump),
                MotionModule(self.delta_bins(), self.horizon, self.dead_zone)]

    def _load_cached(self, module, e: int) -> dict | None:
        path = self.cache_path(module.name, e)
        if not path.is_file():
            return None
        try:
            entry = json.loads(path.read_text())
        except json.JSONDecodeError:
            return None
        return entry["result"] if entry.get("fingerprint") == module.fingerprint() else None

    def _run_one(self, module, ep: EpisodeData) -> None:
        result = module.run(ep)
        write_json(self.cache_path(module.name, ep.index),
                          {"fingerprint": module.fingerprint(), "episode_index": ep.index,
                           "result": result})

    def run(self, concurrent: bool = True) -> AnnotateResult:
        """Annotate every episode (skipping cached work) and write the sidecar.
        ``concurrent=False`` runs the modules one after another (for benchmarks)."""
        from tqdm.auto import tqdm

        t0 = time.perf_counter()
        calls0, hits0 = self.reasoner.calls, self.reasoner.cache_hits
        modules = self.modules()
        episodes = range(self.dataset.num_episodes)
        todo = [(m, e) for e in episodes for m in modules if self._load_cached(m, e) is None]
        resumed = len(modules) * len(episodes) - len(todo)
        bar = tqdm(total=len(todo), desc="annotate", unit="task", disable=not self.progress)
        if concurrent:
            self._run_concurrent(todo, bar)
        else:
            for m in modules:
                for mm, e in todo:
                    if mm is m:
                        self._run_one(m, EpisodeData(self.dataset, e, self.camera))
                        bar.update()
        bar.close()
        summary = self.assemble(modules)
        summary.update(reasoner_calls=self.reasoner.calls - calls0,
                       cache_hits=self.reasoner.cache_hits - hits0, resumed=resumed,
                       computed=len(todo), seconds=round(time.perf_counter() - t0, 3))
        return AnnotateResult(summary, self.out_dir / SIDECAR, self.out_dir / PROVENANCE)

    def _run_concurrent(self, todo: list, bar) -> None:
        shared: dict[int, EpisodeData] = {}
        remaining: dict[int, int] = {}
        for _, e in todo:
            remaining[e] = remaining.get(e, 0) + 1
        lock = threading.Lock()

        def task(module, e: int) -> None:
            with lock:
                ep = shared.setdefault(e, EpisodeData(self.dataset, e, self.camera))
            try:
                self._run_one(module, ep)
            finally:
                with lock:  # free the episode's arrays once its last module is done
                    remaining[e] -= 1
                    if not remaining[e]:
                        shared.pop(e, None)
                bar.update()

        with ThreadPoolExecutor(max_workers=max(1, self.workers)) as pool:
            futures = [pool.submit(task, m, e) for m, e in todo]
            done, _ = wait(futures, return_when=FIRST_EXCEPTION)
            failed = [f for f in done if f.exception()]
            if failed:
                pool.shutdown(wait=True, cancel_futures=True)
                raise failed[0].exception()

    # -- assembly
    def assemble(self, modules: list) -> dict:
        """Build the sidecar from the caches of every module and episode."""
        columns: dict[str, list] = {k: [] for k in SIDECAR_SCHEMA.names}
        for e in range(self.dataset.num_episodes):
            res = {}
            for m in modules:
                res[m.name] = self._load_cached(m, e)
                if res[m.name] is None:
                    raise RuntimeError(f"module {m.name} has no result for episode {e}")
            n = len(res["ee"]["in_view"])
            for m in MODULES[2:]:
                got = len(res[m]["grasped" if m == "motion" else "interpolated"])
                if got != n:
                    raise RuntimeError(f"episode {e}: module {m} has {got} frames, ee has {n}")
            chain = res["intention"]["chain"]
            columns["episode_index"] += [e] * n
            columns["frame_index"] += list(range(n))
            columns["instruction"] += [res["intention"]["instruction"]] * n
            columns["reasoner"] += [chain["reasoner"]] * n
            columns["prompt_version"] += [chain["prompt_version"]] * n
            columns["intention_chain"] += [json.dumps(chain["steps"])] * n
            columns["intention_summary"] += [chain["summary"]] * n
            columns["ee_uv"] += res["ee"]["ee_uv"]
            columns["ee_in_view"] += res["ee"]["in_view"]
            columns["target_name"] += [res["objects"]["target"]] * n
            columns["target_box"] += res["objects"]["boxes"]
            columns["box_interpolated"] += res["objects"]["interpolated"]
            columns["placement_name"] += [res["objects"]["placement"]["name"]] * n
            columns["placement_box"] += res["objects"]["placement"]["boxes"]
            columns["placement_box_interpolated"] += res["objects"]["placement"]["interpolated"]
            columns["delta_tokens"] += res["motion"]["delta_tokens"]
            columns["compact_reasoning"] += res["motion"]["compact"]
            columns["grasped"] += res["motion"]["grasped"]
            columns["object_poses"] += [[np.nan if v is None else v for v in row] for row in res["motion"]["object_poses"]]
        table = pa.table(columns, schema=SIDECAR_SCHEMA)
        out = self.out_dir / SIDECAR
        # unchanged: the file is kept with its mtime, which the stage-2 caches' fingerprints read
        write_parquet(out, table, only_if_changed=True)
        write_json(self.out_dir / PROVENANCE, self.provenance(modules))
        boxes = np.asarray(columns["target_box"], dtype=np.float64).reshape(-1, 4)
        return {
            "frames": table.num_rows,
            "annotated": int(np.isfinite(boxes).all(axis=1).sum()),
            "interpolated": int(sum(columns["box_interpolated"])),
            "out_of_view": int(len(columns["ee_in_view"]) - sum(columns["ee_in_view"])),
            "episodes": self.dataset.num_episodes,
        }

    def provenance(self, modules: list) -> dict:
        return {
            "reasoner": self.reasoner.name,
            "prompt_version": self.reasoner.prompt_version,
            "detector": self.detector.name,
            "detector_path": getattr(self.detector, "path", None),
            "calibration": f"episode metadata 'calibration' (camera {self.camera!r})",
            "delta_bins": BINS,
            "motion": {"horizon": self.horizon, "dead_zone_m": self.dead_zone,
                       "axes": "robot base frame: +x forward, +y left, +z up",
                       "grasp": "commanded gripper action[6] < 0.5 (else state[6])",
                       "object_poses": "hindsight: the gripper site's pose at the last grasp (target) and at its "
                                       "release (placement)"},
            "fingerprints": {m.name: m.fingerprint() for m in modules},
            "code_version": code_version(),
        }


SIDECAR_SCHEMA = pa.schema([
    ("episode_index", pa.int64()),
    ("frame_index", pa.int64()),
    ("instruction", pa.string()),
    ("reasoner", pa.string()),
    ("prompt_version", pa.string()),
    ("intention_chain", pa.string()),  # JSON list of the 4 steps
    ("intention_summary", pa.string()),
    ("ee_uv", pa.list_(pa.float32(), 2)),  # NaN when out of view
    ("ee_in_view", pa.bool_()),
    ("target_name", pa.string()),
    ("target_box", pa.list_(pa.float32(), 4)),  # pixel xyxy, NaN when never detected
    ("box_interpolated", pa.bool_()),
    ("placement_name", pa.string()),
    ("placement_box", pa.list_(pa.float32(), 4)),  # pixel xyxy of where the target goes, NaN when never detected
    ("placement_box_interpolated", pa.bool_()),
    ("delta_tokens", pa.list_(pa.int8(), 6)),
    ("compact_reasoning", pa.string()),
    ("grasped", pa.bool_()),
    # the target's and the placement's poses in hindsight (annotate.motion.hindsight_poses;
    # model.object_poses.ENV_STATE_NAMES), NaN where the episode does not tell
    ("object_poses", pa.list_(pa.float32(), 10)),
])


def code_version() -> str:
    import intentionvla

    version = intentionvla.__version__
    try:
        commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                                cwd=Path(__file__).parent, timeout=5).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        commit = ""
    return f"{version}+{commit}" if commit else version
