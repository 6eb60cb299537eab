"""Crash-safe file writes: write a temporary sibling, fsync it, then `os.replace` it over
the target, so a reader (or a re-run after a crash) sees either the old file or the new
one, never a torn one."""
from __future__ import annotations

import contextlib
import json
import math
import os
import threading
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

TMP_MARK = ".tmp-"


def tmp_path_for(path: Path) -> Path:
    """A temporary sibling of `path` that keeps its suffix (PyAV picks the muxer by it),
    unique per process and thread."""
    return path.with_name(f"{path.stem}{TMP_MARK}{os.getpid()}-{threading.get_ident()}{path.suffix}")


def _fsync(path: Path) -> None:
    with open(path, "rb") as f:
        os.fsync(f.fileno())


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path to write; on success it replaces `path` atomically."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = tmp_path_for(path)
    try:
        yield tmp
        _fsync(tmp)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def write_json(path: str | os.PathLike, obj: Any) -> None:
    """Atomically write `obj` as indented JSON (NaN allowed, as Python's json reads it)."""
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(obj, indent=4, ensure_ascii=False))


def strict_json(obj: Any, **kwargs: Any) -> str:
    """`obj` as standard JSON, NaN and +-Infinity written as null (json.dumps would write
    the non-standard tokens NaN / Infinity, which other JSON readers refuse)."""
    def clean(value: Any) -> Any:
        if isinstance(value, float):
            return value if math.isfinite(value) else None
        if isinstance(value, dict):
            return {k: clean(v) for k, v in value.items()}
        if isinstance(value, (list, tuple)):
            return [clean(v) for v in value]
        return value

    return json.dumps(clean(obj), allow_nan=False, **kwargs)


def read_json(path: str | os.PathLike, what: str = "JSON file",
              version: tuple[str, Any] | None = None) -> Any:
    """Parse a JSON file; a missing or corrupt file raises an error naming `what` and the path.
    `version=(key, expected)` also requires a JSON object whose `key` equals `expected`."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{what} not found: {path}")
    try:
        data = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ValueError(f"{what} {path} is not valid JSON: {exc}") from None
    if version is not None:
        key, expected = version
        got = data.get(key) if isinstance(data, dict) else None
        if got != expected:
            raise ValueError(f"{path}: {key} is {got!r}; this version of intentionvla reads {expected!r} only")
    return data


def write_parquet(path: str | os.PathLike, table: pa.Table, only_if_changed: bool = False) -> bool:
    """Atomically write a pyarrow table as a snappy-compressed parquet file, with a CRC
    checksum per page (`read_parquet` verifies them). `only_if_changed`: a file that already
    holds these exact bytes is left alone (its mtime too). -> whether it was written."""
    sink = pa.BufferOutputStream()
    pq.write_table(table, sink, compression="snappy", write_page_checksum=True)
    data = sink.getvalue().to_pybytes()
    path = Path(path)
    if only_if_changed and path.is_file() and path.read_bytes() == data:
        return False
    with atomic_path(path) as tmp:
        Path(tmp).write_bytes(data)
    return True


def read_parquet(path: str | os.PathLike, **kwargs: Any) -> pa.Table:
    """`pq.read_table` verifying page checksums (files written without them, e.g. by
    lerobot itself, read as before); a missing or corrupt file raises a clear error."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"dataset file missing: {path}")
    try:
        return pq.read_table(path, page_checksum_verification=True, **kwargs)
    except (pa.ArrowException, OSError) as exc:
        raise ValueError(f"corrupt parquet file {path}: {exc}") from exc


def remove_stale_tmp_files(root: Path) -> int:
    """Delete temporary files a crashed writer left under `root`; return how many."""
    stale = [p for p in root.rglob(f"*{TMP_MARK}*") if p.is_file()]
    for p in stale:
        p.unlink(missing_ok=True)
    return len(stale)


def cached_tensors(path: str | os.PathLike, fingerprint: str, compute: Callable[[], dict[str, Any]]) -> dict[str, Any]:
    """The tensors of the safetensors file at `path` when its metadata holds `fingerprint`;
    otherwise `compute()`'s, written there atomically with it (a cache of frozen features)."""
    from safetensors import safe_open
    from safetensors.torch import save_file

    path = Path(path)
    if path.is_file():
        with safe_open(str(path), framework="pt") as f:
            if (f.metadata() or {}).get("fingerprint") == fingerprint:
                return {k: f.get_tensor(k) for k in f.keys()}
    tensors = {k: v.contiguous() for k, v in compute().items()}
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as tmp:
        save_file(tensors, str(tmp), metadata={"fingerprint": fingerprint})
    return tensors

