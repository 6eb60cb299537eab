"""Your own objects and tasks for a run: `--objects FILE` and `--tasks FILE`.

Each file is YAML in the packaged catalog's format (sim/objects.yaml: `name: {keys}`;
sim/tasks.yaml: `tasks: {id: {keys}}` and optional `suites: {name: {keys}}`). A new name
adds an entry; an existing name replaces the keys it gives of that entry (an object's
look and geometry, a task's instructions), and entries that copy it with `like:` follow.
A new task that no suite names gets a suite of its own name.

The files in use live in the environment (INTENTIONVLA_OBJECTS, INTENTIONVLA_TASKS), so
the processes a run spawns (eval and record workers) read the same catalog;
`use_catalog_files` sets them, checks both files at once and returns their digests, which
results files record.
"""
from __future__ import annotations

import hashlib
import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import yaml

OBJECTS_ENV = "INTENTIONVLA_OBJECTS"
TASKS_ENV = "INTENTIONVLA_TASKS"


def objects_file() -> str | None:
    return os.environ.get(OBJECTS_ENV) or None


def tasks_file() -> str | None:
    return os.environ.get(TASKS_ENV) or None


def read_catalog_file(path: str | os.PathLike, what: str) -> dict:
    """A user catalog file as a mapping, or one clear error naming the file."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{what} file not found: {path}")
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise ValueError(f"{path}: not valid YAML: {exc}".replace("\n", " ")) from None
    if not isinstance(data, dict) or not data:
        raise ValueError(f"{path}: must map names to {what} entries, got {type(data).__name__}")
    return data


def check_keys(where: str, raw, known: tuple[str, ...]) -> None:
    """`raw` is a mapping whose keys are all `known`, or one error naming the first other."""
    if not isinstance(raw, dict):
        raise ValueError(f"{where}: must be a mapping of keys ({', '.join(known)}), got {raw!r}")
    unknown = sorted(set(raw) - set(known))
    if unknown:
        raise ValueError(f"{where}: unknown key '{unknown[0]}' (known: {', '.join(known)})")


def merge_entries(base: dict, user: dict) -> dict:
    """`user`'s entries over `base`'s: new names added, an existing name's keys replaced."""
    merged = dict(base)
    for name, entry in user.items():
        if name in base and isinstance(entry, dict) and isinstance(base[name], dict):
            merged[name] = {**base[name], **entry}
        else:
            merged[name] = entry
    return merged


def digest(path: str | os.PathLike) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def catalog_digests() -> dict[str, dict[str, str]]:
    """{"objects" / "tasks": {"path", "sha256"}} of the files in use ({} when none)."""
    files = {"objects": objects_file(), "tasks": tasks_file()}
    return {kind: {"path": path, "sha256": digest(path)} for kind, path in files.items() if path}


def use_catalog_files(objects: str | os.PathLike | None = None,
                      tasks: str | os.PathLike | None = None) -> dict[str, dict[str, str]]:
    """Use these files for the rest of the process and its children (None: the packaged
    catalog alone); both are loaded and checked now, so a mistake stops the run before
    any work. Returns `catalog_digests()`."""
    from intentionvla.sim.objects import load_catalog
    from intentionvla.sim.tasks import list_tasks

    before = objects_file(), tasks_file()
    _set(objects, tasks)
    try:
        load_catalog()
        list_tasks()
        return catalog_digests()
    except Exception:
        _set(*before)
        raise


def _set(objects: str | os.PathLike | None, tasks: str | os.PathLike | None) -> None:
    for env, path in ((OBJECTS_ENV, objects), (TASKS_ENV, tasks)):
        if path is None:
            os.environ.pop(env, None)
        else:
            os.environ[env] = str(Path(path).resolve())


@contextmanager
def catalog_files(objects: str | os.PathLike | None = None,
                  tasks: str | os.PathLike | None = None) -> Iterator[dict[str, dict[str, str]]]:
    """`use_catalog_files` for a block; the previous files are restored after it."""
    before = objects_file(), tasks_file()
    try:
        yield use_catalog_files(objects, tasks)
    finally:
        _set(*before)
