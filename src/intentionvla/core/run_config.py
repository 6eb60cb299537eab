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
    add_command(subparsers, "report", help, run, ReportConfig)   (run gets the parsed config)

A field typed `comma_separated(str)` is one comma-separated word on the command line
(`--suites id-direct,id-intention`). Overrides of another config are typed too, nested as
it is:

    overrides_of(PolicyConfig, exclude=("camera",))  every field optional, None: keep the base's
    --model-overrides.backbone.small.lm-layers 8   (a field typed with those overrides)
    --model-overrides.pose.namer vlm     (an optional nested config: setting any of its fields adds it)
    set_fields(overrides) -> {"backbone": {"small": {"lm_layers": 8}}}   (what was set; what
        `resolved` saves, so a saved config lists only what was set)
"""
from __future__ import annotations

import dataclasses
import functools
import inspect
import shlex
import typing
from collections.abc import Callable, Mapping, Sequence
from typing import Annotated, Any, TypeVar

import tyro
import tyro._docstrings
import tyro.constructors

from intentionvla.core.usage import parse_quietly

Config = TypeVar("Config")


def comma_separated(kind: type, metavar: str | None = None) -> Any:
    """list[kind] given as one comma-separated word on the command line (`metavar`: how
    the help writes the word; default KIND,...)."""
    return Annotated[list[kind], tyro.constructors.PrimitiveConstructorSpec(
        nargs=1, metavar=metavar or f"{kind.__name__.upper()},...",
        instance_from_str=lambda args: [kind(x.strip()) for x in args[0].split(",") if x.strip()],
        is_instance=lambda value: isinstance(value, list),
        str_from_instance=lambda value: [",".join(map(str, value))])]


def _field_help(cls: type, name: str) -> str:
    """A field's help: its comment in `cls`'s source (tyro's own reader, pinned; none if it fails)."""
    try:
        return tyro._docstrings.get_field_docstring(cls, name, ()) or ""
    except Exception:  # noqa: BLE001 - help text only: a tyro upgrade must not break the CLI
        return ""


def _default(f: dataclasses.Field) -> Any:
    """A field's default value (dataclasses.MISSING for a required field)."""
    if f.default_factory is not dataclasses.MISSING:
        return f.default_factory()
    return f.default


@functools.cache
def overrides_of(cls: type, exclude: tuple[str, ...] = ()) -> type:
    """A dataclass with `cls`'s fields, every one optional with default None ("keep the
    base config's value"), nested dataclasses as nested overrides: the typed form of a
    partial config (`set_fields` reads back what was set). Help comes from `cls`'s
    comments. `exclude`: dotted field names left out (settings the run config owns, e.g.
    "backbone.preset"). One class per (cls, exclude); instances pickle."""
    hints = typing.get_type_hints(cls)
    fields = []
    for f in dataclasses.fields(cls):
        if f.name in exclude:
            continue
        hint = hints[f.name]
        if _nested(hint) is not None:  # a dataclass, or an optional one (its overrides set: it is there)
            hint = _nested(hint)
            inner = tuple(e.split(".", 1)[1] for e in exclude if e.startswith(f"{f.name}."))
            nested = overrides_of(hint, inner)
            fields.append((f.name, nested, dataclasses.field(default_factory=nested)))
            continue
        base = _default(f)
        hint_text = "" if base is dataclasses.MISSING else f"(unset: {base!r})"
        fields.append((f.name, Annotated[hint | None, tyro.conf.arg(help=_field_help(cls, f.name),
                                                                    help_behavior_hint=hint_text)], None))
    overrides = dataclasses.make_dataclass(f"{cls.__name__}Overrides", fields)
    overrides.__doc__ = f"Overrides of {cls.__name__}: a field left None keeps its value."
    overrides.__module__ = __name__
    overrides.__overrides_of__ = (cls, exclude)
    overrides.__reduce__ = lambda self: (_rebuild_overrides, (*type(self).__overrides_of__, set_fields(self)))
    return overrides


def _nested(hint: Any) -> type | None:
    """The dataclass a field holds: its type, or X of an `X | None`; None for any other type."""
    if dataclasses.is_dataclass(hint):
        return hint
    args = [a for a in typing.get_args(hint) if a is not type(None)]
    if type(None) in typing.get_args(hint) and len(args) == 1 and dataclasses.is_dataclass(args[0]):
        return args[0]
    return None


def _rebuild_overrides(cls: type, exclude: tuple[str, ...], values: dict[str, Any]) -> Any:
    """Unpickle an `overrides_of(cls, exclude)` instance from the fields it set."""
    return from_dict(overrides_of(cls, exclude), values)


def is_overrides(value: Any) -> bool:
    """Is `value` an instance of an `overrides_of` class?"""
    return hasattr(type(value), "__overrides_of__")


def set_fields(overrides: Any) -> dict[str, Any]:
    """The fields an `overrides_of` instance sets -> a nested dict (None: not set; a nested
    override that sets nothing is left out)."""
    values = {}
    for f in dataclasses.fields(overrides):
        value = getattr(overrides, f.name)
        if dataclasses.is_dataclass(value):
            value = set_fields(value) or None
        if value is not None:
            values[f.name] = value
    return values


def _spec(hint: Any) -> tyro.constructors.PrimitiveConstructorSpec | None:
    """The command-line form a field's annotation declares (comma_separated)."""
    if typing.get_origin(hint) is Annotated:
        for meta in typing.get_args(hint)[1:]:
            if isinstance(meta, tyro.constructors.PrimitiveConstructorSpec):
                return meta
    return None


def parse(cls: type[Config], argv: Sequence[str], prog: str, description: str | None = None,
          default: Config | None = None) -> Config:
    """The CLI generated from `cls` applied to `argv` (`default`: an instance whose values
    are the defaults, a named preset). `-h` prints the help and a bad flag one `error:`
    line naming the problem (core.usage); both leave through SystemExit (0 and 2), as
    argparse does."""
    return parse_quietly(lambda: tyro.cli(cls, args=list(argv), prog=prog,
                                          description=description or inspect.cleandoc(cls.__doc__ or ""),
                                          **({} if default is None else {"default": default})), prog)


def _flag(prefix: str, name: str) -> str:
    return f"--{prefix}{name.replace('_', '-')}"


def _values(value: Any) -> list[str]:
    if isinstance(value, dict):
        return [str(x) for item in value.items() for x in item]
    if isinstance(value, (list, tuple)):
        return [str(v) for v in value]
    return [str(value)]  # None prints as "None", which the generated CLI reads back as None


def to_argv(cfg: Any, prefix: str = "", base: Any = None) -> list[str]:
    """The flags that set every field of a dataclass instance that differs from its default
    (or from `base`'s value: a named config's) and every field without one; nested
    dataclasses as --outer.inner."""
    argv: list[str] = []
    hints = typing.get_type_hints(type(cfg), include_extras=True)
    for f in dataclasses.fields(cfg):
        value = getattr(cfg, f.name)
        if dataclasses.is_dataclass(value):
            argv += to_argv(value, f"{prefix}{f.name.replace('_', '-')}.",
                            None if base is None else getattr(base, f.name))
            continue
        if value == (_default(f) if base is None else getattr(base, f.name)):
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
    """A resolved config saved as JSON (`resolved`), or a partial one, -> the dataclass.
    Fields the data lacks keep their defaults; a key the class does not have is an error
    (a renamed setting or a misspelt key would otherwise be lost without a word)."""
    hints = typing.get_type_hints(cls)
    unknown = sorted(set(data) - {f.name for f in dataclasses.fields(cls)})
    if unknown:
        raise ValueError(f"{cls.__name__} has no settings {unknown} (misspelt, or saved by another version)")
    values = {}
    for f in dataclasses.fields(cls):
        if f.name in data:
            value, nested = data[f.name], _nested(hints[f.name])
            if nested is not None and value is not None and not isinstance(value, nested):
                if dataclasses.is_dataclass(value):  # e.g. a SmallBackboneSpec given for its overrides
                    value = resolved(value)
                if not isinstance(value, Mapping):
                    raise ValueError(f"{cls.__name__}.{f.name} takes the settings of a {nested.__name__} "
                                     f"(a mapping), got {value!r}")
                value = from_dict(nested, value)
            values[f.name] = value
    return cls(**values)


def pop_config(argv: Sequence[str], named: Mapping[str, Any], default: str = "demo") -> tuple[str, list[str]]:
    """(name, the other words) for `--config NAME` (or --config=NAME) in `argv`: the named
    config gives the defaults the other flags then override (`parse(..., default=)`). A
    missing or unknown name is a ValueError listing `named`."""
    argv, name = list(argv), default
    for i, word in enumerate(argv):
        if word == "--config":
            if i + 1 >= len(argv):
                raise ValueError(f"--config needs a name: {', '.join(named)}")
            name = argv[i + 1]
            del argv[i:i + 2]
            break
        if word.startswith("--config="):
            name = word.split("=", 1)[1]
            del argv[i]
            break
    if name not in named:
        raise ValueError(f"--config must be one of {', '.join(named)}, got {name!r}")
    return name, argv


def command_line(prog: str, cfg: Any, config: str = "", base: Any = None) -> str:
    """The shell command that re-runs `cfg` (prog: the command's own words); with a named
    config `config` whose values are `base`: `--config NAME` and the flags that differ."""
    named = ["--config", config] if config else []
    return shlex.join([*shlex.split(prog), *named, *to_argv(cfg, base=base)])


def resolved(cfg: Any) -> dict[str, Any]:
    """The whole config as plain JSON-ready values (saved with the run's outputs); an
    overrides field (`overrides_of`) as the fields it sets."""
    out = {}
    for f in dataclasses.fields(cfg):
        value = getattr(cfg, f.name)
        if is_overrides(value):
            value = set_fields(value)
        elif dataclasses.is_dataclass(value):
            value = resolved(value)
        out[f.name] = value
    return out


def add_command(subparsers, name: str, help: str, run: Callable[[Any], int], config: type | None = None):
    """Register `name` with the argparse dispatcher (intentionvla.cli) so that its words
    reach `run` unparsed: `run` parses them with the CLI generated from its config. With
    `config` (a dataclass) they are parsed here, as the command's own words ("intentionvla
    sim record"), and `run` gets the config."""
    import argparse

    command = subparsers.add_parser(name, help=help, add_help=False, prefix_chars="\0")  # no flags of its own
    command.add_argument("argv", nargs=argparse.REMAINDER)
    if config is None:
        command.set_defaults(func=lambda args: run(list(args.argv)))
    else:
        command.set_defaults(func=lambda args: run(parse(config, args.argv, command.prog)))
    return command
