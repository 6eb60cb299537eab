"""LeRobot v3.0 datasets as plain files (pyarrow + PyAV; lerobot itself is not imported).

Layout written by `LeRobotV3Writer` (N = episode index, c = N // 1000, f = N % 1000):

    meta/info.json                              codebase_version "v3.0", features, totals
    meta/stats.json                             per-feature stats (see `data.stats`)
    meta/tasks.parquet                          task string (pandas index) -> task_index
    meta/episodes/chunk-000/file-000.parquet    one row per episode
    data/chunk-{c:03d}/file-{f:03d}.parquet     the frames of episode N
    videos/<video_key>/chunk-{c:03d}/file-{f:03d}.mp4   episode N of that camera (h264)

One data file and one video per camera per episode is valid v3.0 (each episode row names
its chunk/file indices) and is what makes recording crash-safe: an episode's files are
written to temporaries and moved into place, then the episodes file is rewritten
atomically; that rewrite is the commit. A re-run opens the same root, deletes files of
uncommitted episodes, and goes on. `LeRobotV3Dataset` reads this layout and also
multi-episode files written by lerobot itself.

Integrity: each episode row records the SHA-256 of its videos (`videos/<key>/sha256`),
which the reader verifies once per file before decoding (an MP4 with flipped bits decodes
to smeared frames without an error); parquet pages carry CRCs; info.json's total_frames
and each episode's frame_index (0..length-1, each once) are checked on read. The writer
never writes, nor deletes, through a link that leads out of the dataset folder.
"""
from __future__ import annotations

import fcntl
import hashlib
import json
import os
import string
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa

from intentionvla.core.atomic import (
    TMP_MARK, read_json, read_parquet, remove_stale_tmp_files, write_json, write_parquet,
)
from intentionvla.core.schema import CAMERA, CONTROL_FPS, IMAGE_SIZE, ROBOT_FEATURES, FeatureSpec
from intentionvla.core.video import decode_video, encode_video, video_info
from intentionvla.data import stats as st

CODEBASE_VERSION = "v3.0"
ROBOT_TYPE = "widowx250s"
CHUNKS_SIZE = 1000
DATA_FILES_SIZE_IN_MB = 100
VIDEO_FILES_SIZE_IN_MB = 200
INFO_PATH = "meta/info.json"
STATS_PATH = "meta/stats.json"
TASKS_PATH = "meta/tasks.parquet"
EPISODES_DIR = "meta/episodes"
_CHUNK_FILE = "chunk-{chunk_index:03d}/file-{file_index:03d}"
EPISODES_PATH = EPISODES_DIR + "/" + _CHUNK_FILE + ".parquet"
DATA_PATH = "data/" + _CHUNK_FILE + ".parquet"
VIDEO_PATH = "videos/{video_key}/" + _CHUNK_FILE + ".mp4"
IMAGE_PREFIX = "observation.images."


# Bookkeeping columns every LeRobot dataset has (written by the writer, not the caller).
INDEX_FEATURES: dict[str, FeatureSpec] = {
    "timestamp": FeatureSpec("float32", (1,)),
    "frame_index": FeatureSpec("int64", (1,)),
    "episode_index": FeatureSpec("int64", (1,)),
    "index": FeatureSpec("int64", (1,)),
    "task_index": FeatureSpec("int64", (1,)),
}
# Episode metadata beyond LeRobot's own columns (what the annotator needs).
EPISODE_META: dict[str, type | tuple[type, ...]] = {
    "task_id": str,
    "instruction": str,
    "instruction_kind": str,
    "target_object": str,
    "placement_object": str,
    "object_names": (list, tuple),
    "calibration": (dict, str),  # {camera: calib}; stored as a JSON string
    "seed": (int, np.integer),
}
_META_ARROW = {
    "episode_key": pa.string(), "task_id": pa.string(), "instruction": pa.string(),
    "instruction_kind": pa.string(), "target_object": pa.string(),
    "placement_object": pa.string(), "object_names": pa.list_(pa.string()),
    "calibration": pa.string(), "seed": pa.int64(), "episode_index": pa.int64(),
    "tasks": pa.list_(pa.string()), "length": pa.int64(),
}
SHA256_COLUMN = "videos/{video_key}/sha256"


def file_sha256(path: str | os.PathLike) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def content_fingerprint(root: str | os.PathLike) -> str:
    """SHA-256 over what a dataset holds: every file under meta/ and data/ and the
    annotation sidecars (annotations/, its cache/ aside) byte for byte, and its videos by
    the checksums meta/ records (by name and size where none is recorded, e.g. lerobot's
    own); annotations/provenance.json aside, which records the code version. Moving or copying the dataset keeps it; changing any frame, action, task,
    annotation or video changes it."""
    root = Path(root)
    digest = hashlib.sha256()
    for top in ("meta", "data", "annotations", "videos"):
        for path in sorted(p for p in (root / top).rglob("*") if p.is_file()):
            rel = path.relative_to(root).as_posix()
            # the annotation's cache, and its provenance (which names the code version that
            # wrote it: a re-annotation by a newer commit is the same content)
            if rel.startswith("annotations/cache/") or rel == "annotations/provenance.json" or TMP_MARK in path.name:
                continue
            digest.update(rel.encode() + b"\0")
            if top == "videos":
                digest.update(str(path.stat().st_size).encode())
            else:
                digest.update(file_sha256(path).encode())
    return digest.hexdigest()


def episode_key(meta: Mapping[str, Any]) -> str:
    """Default identity of an episode: what produced it, JSON [task_id, instruction, seed].

    `LeRobotV3Writer.has_episode(key)` answers whether it is recorded, so a re-run skips it.
    Callers with their own notion (the recorder's (task, slot) keys) pass `key=` instead.
    """
    return json.dumps([meta["task_id"], meta["instruction"], int(meta["seed"])])


def video_key(camera: str) -> str:
    return camera if camera.startswith(IMAGE_PREFIX) else IMAGE_PREFIX + camera


def _chunk_file(episode_index: int) -> dict[str, int]:
    return {"chunk_index": episode_index // CHUNKS_SIZE, "file_index": episode_index % CHUNKS_SIZE}


def _arrow_type(spec: FeatureSpec) -> pa.DataType:
    t = pa.float32() if spec.dtype == "float32" else pa.int64()
    if spec.shape == (1,):
        return t
    for n in reversed(spec.shape):
        t = pa.list_(t, n)  # fixed-size lists, innermost last
    return t


def _arrow_column(values: np.ndarray, spec: FeatureSpec) -> pa.Array:
    flat = pa.array(values.reshape(-1), type=_arrow_type(FeatureSpec(spec.dtype, (1,))))
    for n in reversed(spec.shape if spec.shape != (1,) else ()):
        flat = pa.FixedSizeListArray.from_arrays(flat, n)
    return flat


def _column_to_numpy(column: pa.ChunkedArray | pa.Array, shape: Sequence[int]) -> np.ndarray:
    """(T,) arrow column of (nested) lists -> (T, *shape) array; (T,) for shape (1,)."""
    arr = column.combine_chunks() if isinstance(column, pa.ChunkedArray) else column
    n = len(arr)
    while pa.types.is_list(arr.type) or pa.types.is_fixed_size_list(arr.type) or pa.types.is_large_list(arr.type):
        arr = arr.flatten()
    values = arr.to_numpy(zero_copy_only=False)
    return values.reshape(n) if tuple(shape) == (1,) else values.reshape(n, *shape)


def _tasks_table(tasks: Sequence[str]) -> pa.Table:
    """tasks.parquet as pandas writes `DataFrame({"task_index": ...}, index=tasks)`."""
    pandas_meta = {
        "index_columns": ["__index_level_0__"],
        "column_indexes": [{"name": None, "field_name": None, "pandas_type": "unicode",
                            "numpy_type": "object", "metadata": {"encoding": "UTF-8"}}],
        "columns": [
            {"name": "task_index", "field_name": "task_index", "pandas_type": "int64",
             "numpy_type": "int64", "metadata": None},
            {"name": None, "field_name": "__index_level_0__", "pandas_type": "unicode",
             "numpy_type": "object", "metadata": None},
        ],
        "creator": {"library": "pyarrow", "version": pa.__version__},
        "pandas_version": "2.2.0",
    }
    schema = pa.schema([("task_index", pa.int64()), ("__index_level_0__", pa.string())],
                       metadata={b"pandas": json.dumps(pandas_meta).encode()})
    return pa.table({"task_index": list(range(len(tasks))), "__index_level_0__": list(tasks)}, schema=schema)


def _read_tasks(path: Path) -> list[str]:
    table = read_parquet(path)
    name = "task" if "task" in table.column_names else "__index_level_0__"
    if name not in table.column_names or "task_index" not in table.column_names:
        raise ValueError(f"{path} has no task column (columns: {table.column_names})")
    by_index = dict(zip(table["task_index"].to_pylist(), table[name].to_pylist(), strict=True))
    if sorted(by_index) != list(range(len(by_index))):
        raise ValueError(f"{path}: task_index values are not 0..{len(by_index) - 1}")
    return [by_index[i] for i in range(len(by_index))]


def _read_info(root: Path) -> dict:
    path = root / INFO_PATH
    if not path.is_file():
        raise FileNotFoundError(f"not a LeRobot dataset (no {INFO_PATH}): {root}")
    info = read_json(path, "dataset info", version=("codebase_version", CODEBASE_VERSION))
    for key in ("fps", "features", "data_path", "total_episodes", "total_frames"):
        if key not in info:
            raise ValueError(f"{path}: missing required field {key!r}")
    fps = info["fps"]
    if isinstance(fps, bool) or not isinstance(fps, (int, float)) or not 0 < fps < 10_000:
        raise ValueError(f"{path}: fps must be a positive number, got {fps!r}")
    for key in ("total_episodes", "total_frames"):
        if isinstance(info[key], bool) or not isinstance(info[key], int) or info[key] < 0:
            raise ValueError(f"{path}: {key} must be a non-negative integer, got {info[key]!r}")
    features = info["features"]
    if not isinstance(features, dict) or not all(
            isinstance(f, dict) and isinstance(f.get("dtype"), str) and isinstance(f.get("shape"), list)
            for f in features.values()):
        raise ValueError(f"{path}: features must map each name to {{\"dtype\": str, \"shape\": [...]}}, "
                         f"got {type(features).__name__}")
    for key, fields in (("data_path", _DATA_FIELDS), ("video_path", _VIDEO_FIELDS)):
        if info.get(key) is not None:
            _check_template(path, key, info[key], fields)
    return info


_DATA_FIELDS = frozenset({"chunk_index", "file_index"})
_VIDEO_FIELDS = _DATA_FIELDS | {"video_key"}


def _check_template(path: Path, key: str, template: Any, allowed: frozenset[str]) -> None:
    """A file-name template of info.json: plain named fields only (no attribute or index
    access such as {chunk_index.__class__}), a relative path that stays in the dataset."""
    if not isinstance(template, str):
        raise ValueError(f"{path}: {key} must be a string, got {type(template).__name__}")
    try:
        fields = [(name, spec or "") for _, name, spec, _ in string.Formatter().parse(template) if name is not None]
    except ValueError as exc:
        raise ValueError(f"{path}: {key} {template!r} is not a valid template: {exc}") from None
    bad = [n for n, spec in fields if n not in allowed or "{" in spec]
    parts = Path(template).parts
    if bad or Path(template).is_absolute() or ".." in parts or "\\" in template:
        raise ValueError(f"{path}: {key} {template!r} must be a relative path inside the dataset using "
                         f"only the fields {sorted(allowed)}" + (f" (not {bad})" if bad else ""))


def _read_episode_rows(root: Path) -> list[dict]:
    files = sorted((root / EPISODES_DIR).glob("*/*.parquet"))
    if not files:
        raise FileNotFoundError(f"dataset has no episode metadata under {root / EPISODES_DIR}")
    rows = [{k: v for k, v in row.items() if v is not None or not k.endswith("/sha256")}  # rows of older versions
            for f in files for row in read_parquet(f).to_pylist()]
    rows.sort(key=lambda r: r["episode_index"])
    if [r["episode_index"] for r in rows] != list(range(len(rows))):
        raise ValueError(f"{root / EPISODES_DIR}: episode_index values are not 0..{len(rows) - 1}")
    return rows


def _stats_of_row(row: Mapping[str, Any], feature: str) -> st.Stats:
    prefix = f"stats/{feature}/"
    return {k[len(prefix):]: np.asarray(v, dtype=np.float64) for k, v in row.items() if k.startswith(prefix)}


def _feature_layout(features: Mapping[str, dict]) -> dict:
    """Features without the video `info` block (that is derived from the files)."""
    return {k: {f: v for f, v in ft.items() if f != "info"} for k, ft in features.items()}


def _to_json(obj: Any) -> Any:
    if isinstance(obj, np.ndarray | np.generic):
        return obj.tolist()
    raise TypeError(f"not JSON-serializable: {type(obj).__name__}")


def _check_against_stats(path: Path, e: int, frames: Mapping[str, np.ndarray], row: Mapping[str, Any]) -> None:
    """Values outside the episode's own recorded min/max (or NaN where the feature allows
    none) mean the file changed after it was written: a cheap check for files without
    page checksums (lerobot's own, older ones)."""
    for key, values in frames.items():
        low, high = row.get(f"stats/{key}/min"), row.get(f"stats/{key}/max")
        if low is None or high is None or not np.issubdtype(values.dtype, np.number):
            continue
        v = values.astype(np.float64).reshape(len(values), *np.shape(low))
        low, high = np.asarray(low, np.float64), np.asarray(high, np.float64)
        slack = 1e-6 * np.maximum(1.0, np.abs(high - low))
        bad = (v < low - slack) | (v > high + slack) | np.isinf(v)
        spec = ROBOT_FEATURES.get(key) or INDEX_FEATURES.get(key)
        if spec is not None and not spec.allow_nan:
            bad |= np.isnan(v)
        if bad.any():
            frame = int(np.argwhere(bad)[0][0])
            raise ValueError(f"{path}: episode {e} frame {frame}: {key} = {values[frame].tolist()} is outside "
                             f"the recorded range [{low.min()}, {high.max()}]: the file is corrupt")


class LeRobotV3Writer:
    """Writes episodes into a LeRobot v3.0 dataset at `root`, atomically, resumable.

    Opening an existing root resumes it (its fps, cameras and features must match); one
    writer per root at a time (a lock file guards it). Use as a context manager, or call
    `finalize()` (exact stats.json) and `close()`.
    """

    def __init__(
        self,
        root: str | os.PathLike,
        fps: int = CONTROL_FPS,
        cameras: Sequence[str] = (CAMERA,),
        image_shape: tuple[int, int] = (IMAGE_SIZE, IMAGE_SIZE),
        features: Mapping[str, FeatureSpec] | None = None,
        robot_type: str = ROBOT_TYPE,
        source: Mapping[str, Any] | None = None,
    ):
        """`source`: JSON facts about what made the episodes (simulator and expert
        versions), stored as info.json's "source"; resuming requires the same."""
        self.root = Path(root)
        self.fps = int(fps)
        if self.fps <= 0:
            raise ValueError(f"fps must be positive, got {fps}")
        self.frame_features = dict(ROBOT_FEATURES if features is None else features)
        clash = set(self.frame_features) & set(INDEX_FEATURES)
        if clash:
            raise ValueError(f"feature names {sorted(clash)} are reserved for LeRobot bookkeeping")
        self.video_keys = [video_key(c) for c in cameras]
        self.image_shape = (int(image_shape[0]), int(image_shape[1]))
        self.robot_type = robot_type
        self.source = json.loads(json.dumps(dict(source))) if source else None
        self.root.mkdir(parents=True, exist_ok=True)
        self._lock: int | None = self._acquire_lock()
        self.tasks: list[str] = []
        self.rows: list[dict] = []
        self._real_root = self.root.resolve()
        self._info = self._new_info()
        try:
            remove_stale_tmp_files(self.root)
            if (self.root / INFO_PATH).exists():
                self._resume()
        except BaseException:
            self.close()
            raise

    # -- life cycle ---------------------------------------------------------------------
    def _acquire_lock(self) -> int:
        """flock on the root folder itself: no lock file, released if the process dies."""
        fd = os.open(self.root, os.O_RDONLY)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            raise RuntimeError(f"another writer is recording into {self.root}") from None
        return fd

    def close(self) -> None:
        if self._lock is not None:
            os.close(self._lock)  # releases the flock
            self._lock = None

    def __enter__(self) -> "LeRobotV3Writer":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _new_info(self) -> dict:
        h, w = self.image_shape
        features = {k: {"dtype": "video", "shape": [h, w, 3], "names": ["height", "width", "channels"]}
                    for k in self.video_keys}
        features |= {k: s.to_info() for k, s in self.frame_features.items()}
        features |= {k: s.to_info() for k, s in INDEX_FEATURES.items()}
        return {
            "codebase_version": CODEBASE_VERSION,
            "robot_type": self.robot_type,
            "total_episodes": 0,
            "total_frames": 0,
            "total_tasks": 0,
            "chunks_size": CHUNKS_SIZE,
            "data_files_size_in_mb": DATA_FILES_SIZE_IN_MB,
            "video_files_size_in_mb": VIDEO_FILES_SIZE_IN_MB,
            "fps": self.fps,
            "splits": {},
            "data_path": DATA_PATH,
            "video_path": VIDEO_PATH if self.video_keys else None,
            "features": features,
            **({"source": self.source} if self.source else {}),
        }

    def _resume(self) -> None:
        info = _read_info(self.root)
        theirs, ours = _feature_layout(info["features"]), _feature_layout(self._info["features"])
        if info["fps"] != self.fps or theirs != ours:
            raise ValueError(
                f"existing dataset at {self.root} was recorded with fps={info['fps']} and features "
                f"{theirs}; this writer asks fps={self.fps} and features {ours}. Use another output folder."
            )
        if info.get("source") != self.source:
            raise ValueError(f"existing dataset at {self.root} was made by {info.get('source')}; this writer "
                             f"records {self.source}. Use another output folder.")
        self._info = info
        self.tasks = _read_tasks(self.root / TASKS_PATH) if (self.root / TASKS_PATH).exists() else []
        self.rows = _read_episode_rows(self.root) if (self.root / EPISODES_DIR).exists() else []
        for row in self.rows:
            for rel in self._episode_files(row["episode_index"]):
                if not (self.root / rel).is_file():
                    raise ValueError(f"dataset {self.root} is damaged: episode {row['episode_index']} lacks {rel}")
        self._drop_uncommitted_files()
        self._write_info()

    def _episode_files(self, episode_index: int) -> list[str]:
        cf = _chunk_file(episode_index)
        return [DATA_PATH.format(**cf)] + [VIDEO_PATH.format(video_key=k, **cf) for k in self.video_keys]

    def _drop_uncommitted_files(self) -> None:
        """Delete data/video files of episodes that a crash left uncommitted (never a file
        reached through a link out of the dataset)."""
        n = len(self.rows)
        for path in list((self.root / "data").glob("*/*.parquet")) + list((self.root / "videos").glob("*/*/*.mp4")):
            chunk, file = path.parent.name, path.stem
            if chunk.startswith("chunk-") and file.startswith("file-"):
                if int(chunk[6:]) * CHUNKS_SIZE + int(file[5:]) >= n:
                    self._path(path.relative_to(self.root).as_posix()).unlink()

    def _path(self, rel: str) -> Path:
        """`root / rel`, refused (ValueError) when a link on the way leads out of the
        dataset: a write or delete there would land in someone else's folder."""
        path = self.root / rel
        existing = path.parent
        while not existing.exists() and existing != self.root:
            existing = existing.parent
        real = existing.resolve()
        if path.is_symlink():
            real = path.resolve()
        if real != self._real_root and self._real_root not in real.parents:
            link = next((p for p in [path, *path.parents] if p.is_symlink()), existing)
            raise ValueError(f"refusing to write {rel} into {self.root}: {link} is a link to {link.resolve()}, "
                             f"outside the dataset (remove the link, or record into another folder)")
        return path

    # -- queries ------------------------------------------------------------------------
    @property
    def num_episodes(self) -> int:
        return len(self.rows)

    @property
    def num_frames(self) -> int:
        return self.rows[-1]["dataset_to_index"] if self.rows else 0

    def has_episode(self, key: str) -> bool:
        """Whether an episode with this key (see `episode_key`) is already recorded."""
        return any(r["episode_key"] == key for r in self.rows)

    # -- writing ------------------------------------------------------------------------
    def _check_frames(self, frames: Mapping[str, Any]) -> tuple[int, dict[str, np.ndarray]]:
        missing = sorted(set(self.frame_features) - set(frames))
        extra = sorted(set(frames) - set(self.frame_features))
        if missing or extra:
            raise ValueError(f"episode frames: missing features {missing}, unexpected features {extra}")
        out, length = {}, None
        for key, spec in self.frame_features.items():
            arr = np.asarray(frames[key])
            if tuple(spec.shape) == (1,) and arr.ndim == 1:
                arr = arr[:, None]
            if arr.ndim != len(spec.shape) + 1 or arr.shape[1:] != tuple(spec.shape):
                raise ValueError(f"feature {key!r}: expected shape (T, {', '.join(map(str, spec.shape))}), got {arr.shape}")
            length = arr.shape[0] if length is None else length
            if arr.shape[0] != length:
                raise ValueError(f"feature {key!r} has {arr.shape[0]} frames, other features have {length}")
            if not np.issubdtype(arr.dtype, np.number) and arr.dtype != bool:
                raise ValueError(f"feature {key!r}: expected numbers, got dtype {arr.dtype}")
            if np.issubdtype(arr.dtype, np.floating):
                bad = np.isinf(arr) if spec.allow_nan else ~np.isfinite(arr)
                if bad.any():
                    raise ValueError(f"feature {key!r} has {'infinite' if spec.allow_nan else 'non-finite'} values")
            out[key] = arr.astype(spec.dtype)
        if not length:
            raise ValueError("an episode needs at least one frame")
        return length, out

    def _check_videos(self, videos: Mapping[str, Any], length: int) -> dict[str, np.ndarray]:
        given = {video_key(c): v for c, v in videos.items()}
        if sorted(given) != sorted(self.video_keys):
            raise ValueError(f"episode videos: expected cameras {self.video_keys}, got {sorted(given)}")
        want = (length, *self.image_shape, 3)
        for key, v in given.items():
            if not isinstance(v, np.ndarray) or v.dtype != np.uint8 or v.shape != want:
                got = (v.shape, v.dtype) if isinstance(v, np.ndarray) else type(v).__name__
                raise ValueError(f"video {key!r}: expected uint8 array of shape {want}, got {got}")
        return given

    def _check_meta(self, meta: Mapping[str, Any]) -> dict:
        missing = sorted(set(EPISODE_META) - set(meta))
        extra = sorted(set(meta) - set(EPISODE_META))
        if missing or extra:
            raise ValueError(f"episode meta: missing keys {missing}, unexpected keys {extra}")
        for key, kind in EPISODE_META.items():
            if not isinstance(meta[key], kind):
                raise ValueError(f"episode meta {key!r} must be {kind}, got {type(meta[key]).__name__}")
        out = dict(meta)
        out["object_names"] = [str(n) for n in meta["object_names"]]
        out["seed"] = int(meta["seed"])
        calib = meta["calibration"]
        out["calibration"] = calib if isinstance(calib, str) else json.dumps(calib, default=_to_json)
        boxes = self.frame_features.get("observation.gt_boxes")
        if boxes is not None and len(out["object_names"]) > boxes.shape[0]:
            raise ValueError(f"{len(out['object_names'])} object names but gt_boxes has {boxes.shape[0]} rows")
        return out

    def add_episode(
        self,
        frames: Mapping[str, Any],
        videos: Mapping[str, np.ndarray],
        meta: Mapping[str, Any],
        task: str | None = None,
        key: str | None = None,
    ) -> int:
        """Write one episode atomically and return its episode_index.

        frames: {feature: (T, *shape)} for every frame feature; videos: {camera:
        (T, H, W, 3) uint8}; meta: the EPISODE_META keys; task: the language task
        (default: meta["instruction"]); key: identity for `has_episode` (default
        `episode_key(meta)`). Raises ValueError on any shape/key mismatch or a duplicate key.
        """
        length, frames = self._check_frames(frames)
        videos = self._check_videos(videos, length)
        meta = self._check_meta(meta)
        task = meta["instruction"] if task is None else task
        key = episode_key(meta) if key is None else key
        if self.has_episode(key):
            raise ValueError(f"episode {key!r} is already recorded in {self.root}")
        index = self.num_episodes
        start = self.num_frames
        cf = _chunk_file(index)
        data_path = self._path(DATA_PATH.format(**cf))  # every target checked before anything is written
        video_paths = {vk: self._path(VIDEO_PATH.format(video_key=vk, **cf)) for vk in videos}
        for rel in (TASKS_PATH, EPISODES_PATH.format(chunk_index=0, file_index=0), INFO_PATH, STATS_PATH):
            self._path(rel)
        if task not in self.tasks:  # tasks may run ahead of the commit; never behind it
            self.tasks.append(task)
            write_parquet(self._path(TASKS_PATH), _tasks_table(self.tasks))

        bookkeeping = {
            "timestamp": (np.arange(length) / self.fps).astype(np.float32),
            "frame_index": np.arange(length, dtype=np.int64),
            "episode_index": np.full(length, index, dtype=np.int64),
            "index": np.arange(start, start + length, dtype=np.int64),
            "task_index": np.full(length, self.tasks.index(task), dtype=np.int64),
        }
        columns = {**frames, **bookkeeping}
        specs = {**self.frame_features, **INDEX_FEATURES}
        table = pa.table({k: _arrow_column(v, specs[k]) for k, v in columns.items()})
        write_parquet(data_path, table)
        for vk, v in videos.items():
            encode_video(video_paths[vk], v, self.fps)

        row: dict[str, Any] = {
            "episode_index": index, "tasks": [task], "length": length,
            "data/chunk_index": cf["chunk_index"], "data/file_index": cf["file_index"],
            "dataset_from_index": start, "dataset_to_index": start + length,
        }
        for vk in self.video_keys:
            row |= {f"videos/{vk}/chunk_index": cf["chunk_index"], f"videos/{vk}/file_index": cf["file_index"],
                    f"videos/{vk}/from_timestamp": 0.0, f"videos/{vk}/to_timestamp": length / self.fps,
                    SHA256_COLUMN.format(video_key=vk): file_sha256(video_paths[vk])}
        row |= {"meta/episodes/chunk_index": 0, "meta/episodes/file_index": 0, "episode_key": key, **meta}
        ep_stats = {k: st.feature_stats(v) for k, v in columns.items()}
        ep_stats |= {vk: st.image_stats(v) for vk, v in videos.items()}
        for feat, s in ep_stats.items():
            row |= {f"stats/{feat}/{name}": np.asarray(val).tolist() for name, val in s.items()}

        self.rows.append(row)
        try:
            self._write_episodes()  # the commit point
        except BaseException:
            self.rows.pop()
            raise
        self._write_info()
        write_json(self._path(STATS_PATH), st.stats_to_json(self._aggregated_stats()))
        return index

    def _write_episodes(self) -> None:
        names = list(dict.fromkeys(n for r in self.rows for n in r))  # rows of an older version lack checksums
        types = {n: _META_ARROW.get(n, pa.string() if n.endswith("/sha256") else None) for n in names}
        table = pa.table({n: pa.array([r.get(n) for r in self.rows], type=types[n]) for n in names})
        write_parquet(self._path(EPISODES_PATH.format(chunk_index=0, file_index=0)), table)

    def _write_info(self) -> None:
        info = self._info
        info["total_episodes"] = self.num_episodes
        info["total_frames"] = self.num_frames
        info["total_tasks"] = len(self.tasks)
        info["splits"] = {"train": f"0:{self.num_episodes}"} if self.rows else {}
        for vk in self.video_keys:
            if self.rows and "info" not in info["features"][vk]:
                info["features"][vk]["info"] = video_info(self.root / VIDEO_PATH.format(video_key=vk, **_chunk_file(0)))
        write_json(self._path(INFO_PATH), info)

    def _aggregated_stats(self) -> dict[str, st.Stats]:
        feats = [*self.video_keys, *self.frame_features, *INDEX_FEATURES]
        return {f: st.aggregate_stats([_stats_of_row(r, f) for r in self.rows]) for f in feats}

    def finalize(self) -> dict:
        """Write exact stats.json (numeric features over all frames; images aggregated
        from per-episode samples) and info.json; return the info dict."""
        if not self.rows:
            raise ValueError(f"no episodes recorded in {self.root}; nothing to finalize")
        stats = self._aggregated_stats()
        numeric = {**self.frame_features, **INDEX_FEATURES}
        tables = [read_parquet(self.root / DATA_PATH.format(**_chunk_file(r["episode_index"])),
                                columns=list(numeric)) for r in self.rows]
        table = pa.concat_tables(tables)
        for k, spec in numeric.items():
            stats[k] = st.feature_stats(_column_to_numpy(table[k], spec.shape))
        write_json(self._path(STATS_PATH), st.stats_to_json(stats))
        self._write_info()
        return dict(self._info)


class LeRobotV3Dataset:
    """Read access to a LeRobot v3.0 dataset on disk.

    `frame(e, i)` and `episode_video` decode an episode's video once and keep the last
    episode decoded, so sequential or random access within an episode is cheap.
    """

    def __init__(self, root: str | os.PathLike):
        self.root = Path(root)
        if not self.root.is_dir():
            raise FileNotFoundError(f"dataset folder not found: {self.root}")
        self.info = _read_info(self.root)
        self.features: dict[str, dict] = self.info["features"]
        self.tasks = _read_tasks(self.root / TASKS_PATH)
        self._rows = _read_episode_rows(self.root)
        if len(self._rows) != self.info["total_episodes"]:
            raise ValueError(f"{self.root}: info.json says {self.info['total_episodes']} episodes, "
                             f"episode metadata has {len(self._rows)}")
        held = sum(int(r["length"]) for r in self._rows)
        if held != self.info["total_frames"]:
            raise ValueError(f"{self.root}: info.json says total_frames {self.info['total_frames']}, its "
                             f"{len(self._rows)} episodes hold {held} frames: the metadata is corrupt")
        self._verified: set[Path] = set()  # video files whose checksum matched
        stats_path = self.root / STATS_PATH
        try:
            self.stats = st.stats_from_json(json.loads(stats_path.read_text())) if stats_path.is_file() else {}
        except json.JSONDecodeError as exc:
            raise ValueError(f"corrupt {stats_path}: {exc}") from exc
        self._cached_episode: int | None = None
        self._cached_frames: dict[str, np.ndarray] = {}
        self._cached_videos: dict[str, np.ndarray] = {}

    # -- summary ------------------------------------------------------------------------
    @property
    def fps(self) -> int:
        return int(self.info["fps"])

    @property
    def num_episodes(self) -> int:
        return len(self._rows)

    @property
    def num_frames(self) -> int:
        return int(self.info["total_frames"])

    @property
    def video_keys(self) -> list[str]:
        """Feature keys of the videos, e.g. ["observation.images.front"]."""
        return [k for k, f in self.features.items() if f["dtype"] == "video"]

    @property
    def camera_keys(self) -> list[str]:
        """Camera names, e.g. ["front", "wrist"] (accepted wherever a camera is asked)."""
        return [k.removeprefix(IMAGE_PREFIX) for k in self.video_keys]

    def __len__(self) -> int:
        return self.num_frames

    def _row(self, e: int) -> dict:
        if not 0 <= e < self.num_episodes:
            raise IndexError(f"episode {e} out of range: dataset has {self.num_episodes} episodes")
        return self._rows[e]

    def episode_length(self, e: int) -> int:
        return int(self._row(e)["length"])

    def _file(self, template: str, **fields: Any) -> Path:
        """A file named by info.json's `template` (checked by `_read_info`), kept inside the
        dataset folder whatever the fields hold (a video key with "../" included)."""
        path = self.root / self.info[template].format(**fields)
        if self.root.resolve() not in path.resolve().parents:
            raise ValueError(f"{self.root / INFO_PATH}: {template} names {path}, outside the dataset")
        return path

    # -- episodes -----------------------------------------------------------------------
    def episode_meta(self, e: int) -> dict:
        """Episode row without stats columns; `calibration` parsed to a dict, `task` added."""
        meta = {k: v for k, v in self._row(e).items() if not k.startswith("stats/")}
        if isinstance(meta.get("calibration"), str):
            try:
                meta["calibration"] = json.loads(meta["calibration"])
            except json.JSONDecodeError as exc:
                raise ValueError(f"episode {e}: calibration is not valid JSON: {exc}") from exc
        meta["task"] = meta["tasks"][0] if meta.get("tasks") else None
        return meta

    def _select(self, e: int) -> None:
        if self._cached_episode != e:
            self._cached_episode, self._cached_frames, self._cached_videos = e, {}, {}

    def episode_frames(self, e: int) -> dict[str, np.ndarray]:
        """All non-video features of episode e: {key: (T, *shape)} ((T,) for scalars)."""
        row = self._row(e)
        self._select(e)
        if not self._cached_frames:
            path = self._file("data_path", chunk_index=row["data/chunk_index"], file_index=row["data/file_index"])
            table = read_parquet(path, filters=[("episode_index", "=", e)])
            if table.num_rows != row["length"]:
                raise ValueError(f"{path}: episode {e} has {table.num_rows} frames, metadata says {row['length']}")
            keys = [k for k, f in self.features.items() if f["dtype"] != "video"]
            missing = [k for k in keys if k not in table.column_names]
            if missing:
                raise ValueError(f"{path} lacks feature columns {missing}")
            index = table["frame_index"].to_numpy()
            order = np.argsort(index, kind="stable")
            if not np.array_equal(index[order], np.arange(len(index))):
                values, counts = np.unique(index, return_counts=True)
                detail = (f"frame_index {int(values[counts > 1][0])} appears {int(counts.max())} times"
                          if (counts > 1).any() else f"frame_index runs {int(index.min())}..{int(index.max())}")
                raise ValueError(f"{path}: episode {e}: {detail}, expected each of 0..{len(index) - 1} once: "
                                 f"the file is corrupt")
            frames = {k: _column_to_numpy(table[k], self.features[k]["shape"])[order] for k in keys}
            _check_against_stats(path, e, frames, row)
            self._cached_frames = frames
        return self._cached_frames

    def episode_video(self, e: int, camera: str) -> np.ndarray:
        """(T, H, W, 3) uint8 RGB frames of episode e for `camera` ("front" or its key)."""
        vk = video_key(camera)
        if vk not in self.video_keys:
            raise KeyError(f"no camera {camera!r} in dataset; cameras: {self.camera_keys}")
        row = self._row(e)
        self._select(e)
        if vk not in self._cached_videos:
            path = self._file("video_path", video_key=vk, chunk_index=row[f"videos/{vk}/chunk_index"],
                              file_index=row[f"videos/{vk}/file_index"])
            self._verify(path, row.get(SHA256_COLUMN.format(video_key=vk)), e)
            frames, _ = decode_video(path, row[f"videos/{vk}/from_timestamp"], row[f"videos/{vk}/to_timestamp"])
            if len(frames) != row["length"]:
                raise ValueError(f"{path}: decoded {len(frames)} frames for episode {e}, metadata says {row['length']}")
            self._cached_videos[vk] = frames
        return self._cached_videos[vk]

    def _verify(self, path: Path, recorded: str | None, e: int) -> None:
        """The file's SHA-256 against the one recorded when it was written (once per file)."""
        if recorded is None or path in self._verified:
            return
        if not path.is_file():
            raise FileNotFoundError(f"dataset file missing: {path}")
        if file_sha256(path) != recorded:
            raise ValueError(f"{path}: its SHA-256 differs from the one recorded when episode {e} was written: "
                             f"the video is corrupt (restore the file, or record the episode again)")
        self._verified.add(path)

    def frame(self, e: int, i: int) -> dict[str, Any]:
        """Frame i of episode e: every feature by its key (videos as (H, W, 3) uint8) + "task"."""
        length = self.episode_length(e)
        if not 0 <= i < length:
            raise IndexError(f"frame {i} out of range: episode {e} has {length} frames")
        item: dict[str, Any] = {k: v[i] for k, v in self.episode_frames(e).items()}
        for vk in self.video_keys:
            item[vk] = self.episode_video(e, vk)[i]
        item["task"] = self.tasks[int(item["task_index"])]
        return item
