"""Typed run configs: a command's options are one dataclass, its CLI is generated from it
(tyro: flags, types, defaults and help from the fields and their comments), the resolved
config is saved with what the run writes, and the command line that reproduces a run is
derived from that config, never re-listed by hand.

    parse(EvalConfig, ["--policy", "expert", ...], "intentionvla eval") -> EvalConfig(...)
    to_argv(cfg) -> ["--policy", "expert", ...]      (parse(type(cfg), to_argv(cfg)) == cfg)
    command_line("intentionvla eval", cfg) -> "intentionvla eval --policy expert ..."
    resolved(cfg) -> {"policy": "expert", ...}       (JSON-ready, nested dataclasses as dicts)
    from_dict(Stage2Config, saved) -> Stage2Config(...)  (a saved resolved config, read back)
    add_command(subparsers, "eval", help, run)       (the dispatcher hands run its argv untouched)

A field typed `JsonObject` is one JSON flag (free-form overrides: `--model-overrides '{...}'`),
one typed `comma_separated(str)` one comma-separated word (`--suites id-direct,id-intention`).
"""
from __future__ import annotations

import dataclasses
import json
import shlex
import typing
from collections.abc import Callable, Mapping, Sequence
from typing import Annotated, Any, TypeVar

import tyro
import tyro.constructors

Config = TypeVar("Config")


def json_object(text: str) -> dict[str, Any]:
    """A JSON object given on the command line -> dict (anything else is a clear error)."""
    try:
        value = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ValueError(f"not valid JSON ({exc}): {text}") from None
    if not isinstance(value, dict):
        raise ValueError(f"expected a JSON object, got {text}")
    return value


JsonObject = Annotated[dict[str, Any], tyro.constructors.PrimitiveConstructorSpec(
    nargs=1, metavar="JSON", instance_from_str=lambda args: json_object(args[0]),
    is_instance=lambda value: isinstance(value, dict),
    str_from_instance=lambda value: [json.dumps(value, sort_keys=True)])]


def comma_separated(kind: type) -> Any:
    """list[kind] given as one comma-separated word on the command line."""
    return Annotated[list[kind], tyro.constructors.PrimitiveConstructorSpec(
        nargs=1, metavar=f"{kind.__name__.upper()},...",
        instance_from_str=lambda args: [kind(x.strip()) for x in args[0].split(",") if x.strip()],
        is_instance=lambda value: isinstance(value, list),
        str_from_instance=lambda value: [",".join(map(str, value))])]


def _spec(hint: Any) -> tyro.constructors.PrimitiveConstructorSpec | None:
    """The command-line form a field's annotation declares (JsonObject, comma_separated)."""
    if typing.get_origin(hint) is Annotated:
        for meta in typing.get_args(hint)[1:]:
            if isinstance(meta, tyro.constructors.PrimitiveConstructorSpec):
                return meta
    return None


def parse(cls: type[Config], argv: Sequence[str], prog: str, description: str | None = None,
          default: Config | None = None) -> Config:
    """The CLI generated from `cls` applied to `argv` (`default`: an instance whose values
    are the defaults, a named preset). `-h` prints the help and a bad flag the usage and
    the problem; both leave through SystemExit (0 and 2), as argparse does."""
    return tyro.cli(cls, args=list(argv), prog=prog, description=description or (cls.__doc__ or "").strip(),
                    **({} if default is None else {"default": default}))


def _flag(prefix: str, name: str) -> str:
    return f"--{prefix}{name.replace('_', '-')}"


def _values(value: Any) -> list[str]:
    if isinstance(value, dict):
        return [str(x) for item in value.items() for x in item]
    if isinstance(value, (list, tuple)):
        return [str(v) for v in value]
    return [str(value)]  # None prints as "None", which the generated CLI reads back as None


def to_argv(cfg: Any, prefix: str = "") -> list[str]:
    """The flags that set every field of a dataclass instance that differs from its default
    (and every field without one); nested dataclasses as --outer.inner."""
    argv: list[str] = []
    hints = typing.get_type_hints(type(cfg), include_extras=True)
    for f in dataclasses.fields(cfg):
        value = getattr(cfg, f.name)
        if dataclasses.is_dataclass(value):
            argv += to_argv(value, f"{prefix}{f.name.replace('_', '-')}.")
            continue
        if f.default is not dataclasses.MISSING:
            default = f.default
        elif f.default_factory is not dataclasses.MISSING:
            default = f.default_factory()
        else:
            default = dataclasses.MISSING
        if value == default:
            continue
        spec = _spec(hints[f.name])
        if isinstance(value, bool) and hints[f.name] is bool:  # a flag pair; `bool | None` takes a value
            argv.append(_flag(prefix, f.name if value else f"no_{f.name}"))
        elif spec is not None:
            argv += [_flag(prefix, f.name), *spec.str_from_instance(value)]
        else:
            argv += [_flag(prefix, f.name), *_values(value)]
    return argv


def from_dict(cls: type[Config], data: Mapping[str, Any]) -> Config:
    """A resolved config saved as JSON (`resolved`) -> the dataclass. Fields the saved one
    lacks keep their defaults; a key the class no longer has is an error (a renamed setting
    would otherwise be lost without a word)."""
    hints = typing.get_type_hints(cls)
    unknown = sorted(set(data) - {f.name for f in dataclasses.fields(cls)})
    if unknown:
        raise ValueError(f"the saved {cls.__name__} has settings this version does not know: {unknown}")
    values = {}
    for f in dataclasses.fields(cls):
        if f.name in data:
            value = data[f.name]
            nested = hints[f.name]
            values[f.name] = from_dict(nested, value) if dataclasses.is_dataclass(nested) else value
    return cls(**values)


def command_line(prog: str, cfg: Any) -> str:
    """The shell command that re-runs `cfg` (prog: the command's own words)."""
    return shlex.join([*shlex.split(prog), *to_argv(cfg)])


def resolved(cfg: Any) -> dict[str, Any]:
    """The whole config as plain JSON-ready values (saved with the run's outputs)."""
    return dataclasses.asdict(cfg)


def add_command(subparsers, name: str, help: str, run: Callable[[list[str]], int]):
    """Register `name` with the argparse dispatcher (intentionvla.cli) so that its words
    reach `run` unparsed: `run` parses them with the CLI generated from its config."""
    import argparse

    command = subparsers.add_parser(name, help=help, add_help=False, prefix_chars="\0")  # no flags of its own
    command.add_argument("argv", nargs=argparse.REMAINDER)
    command.set_defaults(func=lambda args: run(list(args.argv)))
    return command
