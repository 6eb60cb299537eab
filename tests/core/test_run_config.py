"""Run configs (core.run_config): the generated CLI reads back exactly the command derived
from a config, nested dataclasses, lists, dicts, None and booleans included."""
from __future__ import annotations

import dataclasses
import pickle
from dataclasses import dataclass, field

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from intentionvla.core.run_config import (_field_help, command_line, from_dict, overrides_of, parse, resolved,
                                          set_fields, to_argv)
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


InnerOverrides = overrides_of(Outer)


@dataclass
class WithOverrides:
    out: str = "o"
    overrides: InnerOverrides = field(default_factory=InnerOverrides)


def test_overrides_are_typed_nested_flags_and_say_only_what_was_set(capsys):
    cfg = parse(WithOverrides, ["--overrides.steps", "3", "--overrides.inner.enabled", "False",
                                "--overrides.inner.names", "a", "b"], "test")
    assert set_fields(cfg.overrides) == {"steps": 3, "inner": {"enabled": False, "names": ["a", "b"]}}
    assert set_fields(InnerOverrides()) == {}  # an unset nested override is left out
    assert parse(WithOverrides, to_argv(cfg), "test") == cfg
    assert from_dict(InnerOverrides, {"inner": {"rate": 2.0}}).inner.rate == 2.0
    with pytest.raises(ValueError, match=r"no settings \['rat'\]"):
        from_dict(InnerOverrides, {"inner": {"rat": 2.0}})
    with pytest.raises(SystemExit):
        parse(WithOverrides, ["--overrides.inner.rat", "1"], "test")
    capsys.readouterr()
    with pytest.raises(SystemExit):
        parse(WithOverrides, ["--help"], "test")
    assert "a flag whose default is on (unset: True)" in capsys.readouterr().out  # the base's comment
    assert overrides_of(Outer) is InnerOverrides  # one class per base config
    assert not hasattr(overrides_of(Outer, ("inner.names", "steps")).__dataclass_fields__["inner"].type(), "names")


def test_stage1_model_overrides_flags_dicts_and_saved_configs_agree():
    from intentionvla.train.stage1 import Stage1Config, model_override_flags, policy_config

    wanted = {"pose": {"objects": ["phone", "hand"]}, "backbone": {"small": {"lm_layers": 8}}}
    flags = model_override_flags(wanted)
    assert "--model-overrides.backbone.small.lm-layers" in flags and "--model-overrides.pose.objects" in flags
    cfg = parse(Stage1Config, ["--out", "o", "--preset", "small", *flags], "intentionvla train stage1")
    assert cfg == Stage1Config(out="o", preset="small", model_overrides=wanted)
    assert cfg.run_config()["model_overrides"] == wanted  # the form checkpoints of earlier versions saved
    assert from_dict(Stage1Config, {"out": "o", "preset": "small", "model_overrides": wanted}) == cfg
    assert from_dict(Stage1Config, resolved(cfg)) == cfg
    assert resolved(cfg)["model_overrides"] == wanted  # saved as what was set
    assert pickle.loads(pickle.dumps(cfg)) == cfg  # a spawned worker gets the same config
    policy = policy_config(dataclasses.replace(cfg, model_overrides={**wanted, "backbone": {
        "small": {"lm_layers": 8, "pretrained": False}}}))
    assert policy.pose.objects == ["phone", "hand"] and policy.backbone.small.lm_layers == 8
    assert policy.backbone.preset == "small"
    assert policy.backbone.small.image_grid == 7 and policy.pose.namer == "vlm"  # unset: the defaults
    assert policy_config(Stage1Config(out="o", preset="tiny")).pose is None  # no override: no pose head
    with pytest.raises(ValueError, match=r"bad model override: .*\['num_querys'\]"):
        Stage1Config(out="o", model_overrides={"num_querys": 3})
    with pytest.raises(ValueError, match="bad model override: .*camera"):  # the run's own setting
        Stage1Config(out="o", model_overrides={"camera": "wrist"})
    with pytest.raises(ValueError, match="takes the settings of a"):
        Stage1Config(out="o", model_overrides={"backbone": 3})
    with pytest.raises(SystemExit):
        parse(Stage1Config, ["--out", "o", "--model-overrides.backbone.preset", "small"], "intentionvla train stage1")
    from intentionvla.model import SmallBackboneSpec
    spec = Stage1Config(out="o", model_overrides={"backbone": {"small": SmallBackboneSpec(lm_layers=8)}})
    assert set_fields(spec.model_overrides)["backbone"]["small"]["lm_layers"] == 8


def test_every_model_override_has_its_own_help():
    from intentionvla.model.configuration_intentionvla import PolicyConfig

    helps = [_field_help(PolicyConfig, f.name) for f in dataclasses.fields(PolicyConfig)]
    written = [h for h in helps if h]
    assert len(written) == len(set(written)) and len(written) >= len(helps) - 1  # backbone: a nested group
