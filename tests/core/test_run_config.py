"""Run configs (core.run_config): the generated CLI reads back exactly the command derived
from a config, nested dataclasses, lists, dicts, None and booleans included."""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from intentionvla.core.run_config import command_line, parse, resolved, to_argv
from intentionvla.eval.config import EvalConfig


@dataclass
class Inner:
    rate: float = 0.5  # a float
    enabled: bool = True  # a flag whose default is on
    names: list[str] = field(default_factory=list)  # a list


@dataclass
class Outer:
    out: str  # required
    steps: int = 10
    weights: dict[str, float] = field(default_factory=dict)
    limit: int | None = None
    verbose: bool = False
    inner: Inner = field(default_factory=Inner)


words = st.text(st.characters(min_codepoint=97, max_codepoint=122), min_size=1, max_size=8)
floats = st.floats(-1e3, 1e3, allow_nan=False).filter(lambda x: x != 0 or str(x) == "0.0")
outer = st.builds(Outer, out=words, steps=st.integers(-5, 10 ** 6),
                  weights=st.dictionaries(words, floats, max_size=3), limit=st.none() | st.integers(0, 99),
                  verbose=st.booleans(),
                  inner=st.builds(Inner, rate=floats, enabled=st.booleans(), names=st.lists(words, max_size=3)))


@settings(max_examples=60, deadline=None)
@given(outer)
def test_the_derived_flags_parse_back_to_the_same_config(cfg):
    assert parse(Outer, to_argv(cfg), "test") == cfg


def test_only_what_differs_from_the_defaults_is_written():
    assert to_argv(Outer(out="x")) == ["--out", "x"]
    cfg = Outer(out="x", verbose=True, limit=3, inner=Inner(enabled=False, names=["a", "b"]))
    assert to_argv(cfg) == ["--out", "x", "--limit", "3", "--verbose", "--inner.no-enabled", "--inner.names", "a", "b"]
    assert command_line("intentionvla test", Outer(out="a b")) == "intentionvla test --out 'a b'"
    assert resolved(cfg)["inner"] == {"rate": 0.5, "enabled": False, "names": ["a", "b"]}


def test_eval_config_round_trips_and_says_what_is_missing(capsys):
    cfg = EvalConfig(policy="expert", suite="id-direct,hri-static", trials=3, json="r.json", steps_per_chunk=8,
                     temporal_ensemble=True, ablation="full", progress=False)
    assert parse(EvalConfig, to_argv(cfg), "intentionvla eval") == cfg
    assert set(cfg.evaluate_kwargs()) == {f.name for f in dataclasses.fields(EvalConfig)} - {"policy", "suite",
                                                                                              "trials", "json"}
    with pytest.raises(SystemExit) as exc:
        parse(EvalConfig, ["--policy", "expert"], "intentionvla eval")
    assert exc.value.code == 2 and "--suite" in capsys.readouterr().err
    with pytest.raises(ValueError, match="--trials must be >= 1"):
        EvalConfig(policy="expert", suite="id-direct", trials=0, json="r.json").validate()
