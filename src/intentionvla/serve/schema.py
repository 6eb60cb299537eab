"""Observation schemas: what a policy accepts, checked field by field before inference.

A schema maps each observation key to a `FieldSpec` (kind, accepted dtypes, shape with
`None` for any size, value range, required or not). Unknown keys are REJECTED, with the
accepted keys listed in the error: a misspelt key ("imgae") must not silently fall back
to a default. The server adds its own control fields (`CONTROL_FIELDS`) on top.

A policy declares its schema as `observation_schema`: either an `ObservationSchema` or the
JSON form `{key: {"dtype": "uint8" | ["float32", ...] | "str" | "bool", "shape": [...],
"low": x | [..], "high": x | [..], "required": bool, "max_len": n}}`.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence

import numpy as np

from intentionvla.core.schema import STATE_DIM

Bound = float | tuple[float, ...] | None


class SchemaError(ValueError):
    """An observation that does not match the policy's schema."""


@dataclass(frozen=True)
class FieldSpec:
    """One observation field. `dtypes` empty with kind "array" means any numeric dtype."""

    kind: str = "array"  # "array" | "str" | "bool" | "int"
    dtypes: tuple[str, ...] = ()
    shape: tuple[int | None, ...] = ()
    low: Bound = None  # per element, or per index of the last axis
    high: Bound = None
    required: bool = True
    cast: str | None = None  # convert accepted arrays to this dtype
    max_len: int = 1024  # strings: characters
    description: str = ""

    def to_json(self) -> dict:
        out: dict[str, Any] = {"dtype": list(self.dtypes) or self.kind, "required": self.required}
        if self.kind == "array":
            out.update(shape=list(self.shape), low=self.low, high=self.high)
        if self.kind == "str":
            out["max_len"] = self.max_len
        if self.description:
            out["description"] = self.description
        return out

    @classmethod
    def from_json(cls, name: str, spec: Mapping[str, Any]) -> "FieldSpec":
        dtype = spec.get("dtype", spec.get("type", "float32"))
        if dtype in ("str", "string"):
            return cls(kind="str", required=spec.get("required", True),
                       max_len=int(spec.get("max_len", 1024)))
        if dtype in ("bool", "int"):
            return cls(kind=dtype, required=spec.get("required", True))
        dtypes = (dtype,) if isinstance(dtype, str) else tuple(dtype)
        for d in dtypes:
            np.dtype(d)  # raises TypeError on a typo in the policy's declaration
        shape = tuple(None if n in (None, -1) else int(n) for n in spec.get("shape", ()))
        as_bound = lambda b: tuple(b) if isinstance(b, (list, tuple)) else b  # noqa: E731
        return cls(kind="array", dtypes=dtypes, shape=shape, low=as_bound(spec.get("low")),
                   high=as_bound(spec.get("high")), required=spec.get("required", True),
                   cast=spec.get("cast"), description=spec.get("description", spec.get("note", "")))


@dataclass(frozen=True)
class ObservationSchema:
    fields: Mapping[str, FieldSpec] = field(default_factory=dict)

    @classmethod
    def from_obj(cls, obj: Any) -> "ObservationSchema":
        """Accept an `ObservationSchema` or its JSON form (see module docstring)."""
        return split_policy_schema(obj)[0]

    def extended(self, extra: Mapping[str, FieldSpec]) -> "ObservationSchema":
        return ObservationSchema({**self.fields, **extra})

    def to_json(self) -> dict:
        return {name: spec.to_json() for name, spec in self.fields.items()}

    def validate(self, obs: Any) -> dict[str, Any]:
        """Return the checked (and cast) observation; raise `SchemaError` naming the key."""
        if not isinstance(obs, dict):
            raise SchemaError(f"observation must be a map of named fields, got {type(obs).__name__}")
        unknown = sorted(set(obs) - set(self.fields))
        if unknown:
            raise SchemaError(f"unknown observation key(s) {unknown}; accepted: {sorted(self.fields)}")
        out: dict[str, Any] = {}
        for name, spec in self.fields.items():
            if name not in obs or obs[name] is None:
                if spec.required:
                    raise SchemaError(f"missing required observation key '{name}'")
                continue
            out[name] = _check_field(name, spec, obs[name])
        return out


# Keys of a policy's declaration that describe outputs, not observation fields.
OUTPUT_KEYS = frozenset({"actions"})


def split_policy_schema(obj: Any) -> tuple[ObservationSchema, dict[str, Any]]:
    """A policy's `observation_schema` -> (input fields, everything else as metadata).

    Field entries are maps with a "dtype" or "type"; other entries (e.g. "policy_type",
    "prompt_template") and the output description "actions" become metadata."""
    if isinstance(obj, ObservationSchema):
        return obj, {}
    if not isinstance(obj, Mapping):
        raise TypeError(f"observation_schema must be an ObservationSchema or a dict, got {type(obj).__name__}")
    fields, extras = {}, {}
    for key, value in obj.items():
        if isinstance(value, FieldSpec):
            fields[key] = value
        elif key not in OUTPUT_KEYS and isinstance(value, Mapping) and ("dtype" in value or "type" in value):
            fields[key] = FieldSpec.from_json(key, value)
        else:
            extras[key] = value
    return ObservationSchema(fields), extras


def _check_field(name: str, spec: FieldSpec, value: Any) -> Any:
    if spec.kind == "str":
        if not isinstance(value, str):
            raise SchemaError(f"'{name}' must be a string, got {type(value).__name__}")
        if len(value) > spec.max_len:
            raise SchemaError(f"'{name}' is {len(value)} characters, over the limit of {spec.max_len}")
        return value
    if spec.kind == "bool":
        if not isinstance(value, (bool, np.bool_)):
            raise SchemaError(f"'{name}' must be a boolean, got {type(value).__name__}")
        return bool(value)
    if spec.kind == "int":
        if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
            raise SchemaError(f"'{name}' must be an integer, got {type(value).__name__}")
        if not 0 <= int(value) < 2**31:
            raise SchemaError(f"'{name}' = {int(value)} is outside [0, 2**31)")
        return int(value)
    return _check_array(name, spec, value)


def _check_array(name: str, spec: FieldSpec, value: Any) -> np.ndarray:
    if not isinstance(value, np.ndarray):
        raise SchemaError(f"'{name}' must be a numpy array, got {type(value).__name__}")
    if spec.dtypes and value.dtype.name not in spec.dtypes:
        raise SchemaError(f"'{name}' has dtype {value.dtype.name}; accepted: {list(spec.dtypes)}")
    if value.dtype.kind not in "biuf":
        raise SchemaError(f"'{name}' has non-numeric dtype {value.dtype}")
    if len(value.shape) != len(spec.shape) or any(
        want is not None and got != want for got, want in zip(value.shape, spec.shape)
    ):
        want = tuple("*" if n is None else n for n in spec.shape)
        raise SchemaError(f"'{name}' has shape {value.shape}; expected {want}")
    if value.dtype.kind == "f" and not np.isfinite(value).all():
        raise SchemaError(f"'{name}' contains NaN or Inf")
    _check_range(name, value, spec.low, lambda v, b: v < b, "below")
    _check_range(name, value, spec.high, lambda v, b: v > b, "above")
    return value.astype(spec.cast, copy=False) if spec.cast else value


def _check_range(name: str, value: np.ndarray, bound: Bound, bad, word: str) -> None:
    if bound is None or value.size == 0:
        return
    limit = np.asarray(bound, dtype=np.float64)  # scalar or (last axis,)
    offending = bad(value.astype(np.float64), limit)
    if offending.any():
        index = tuple(int(i) for i in np.argwhere(offending)[0])
        lim = limit if limit.ndim == 0 else limit[index[-1]]
        raise SchemaError(f"'{name}'{list(index)} = {value[index]!r} is {word} the allowed {float(lim)}")


def default_observation_schema(state_low: Sequence[float] | None = None,
                               state_high: Sequence[float] | None = None) -> ObservationSchema:
    """The project's observation (docs/architecture.md): RGB image, instruction, 7-D state."""
    low = tuple(state_low) if state_low is not None else (-2.0, -2.0, -2.0, -7.0, -7.0, -7.0, 0.0)
    high = tuple(state_high) if state_high is not None else (2.0, 2.0, 2.0, 7.0, 7.0, 7.0, 1.0)
    return ObservationSchema({
        "image": FieldSpec(dtypes=("uint8",), shape=(None, None, 3),
                           description="RGB front camera (H, W, 3) uint8"),
        "instruction": FieldSpec(kind="str", max_len=1024, description="task instruction"),
        "state": FieldSpec(dtypes=("float32", "float64"), shape=(STATE_DIM,), low=low, high=high,
                           cast="float32", required=False,
                           description="[x, y, z, roll, pitch, yaw, gripper] (m, rad, [0,1])"),
    })


# Fields the server itself understands (they are not passed to the policy as-is).
CONTROL_FIELDS: dict[str, FieldSpec] = {
    "reasoning": FieldSpec(kind="str", required=False, max_len=1024,
                           description="compact reasoning to reuse (skips decoding)"),
    "reuse_reasoning": FieldSpec(kind="bool", required=False,
                                 description="reuse this connection's last reasoning"),
    "seed": FieldSpec(kind="int", required=False,
                      description="this request's diffusion noise seed (eval's episodes send it to replay exactly)"),
}


# Other names clients use for a field: openpi's clients and examples send the instruction
# as "prompt". The server accepts an alias when the schema has the field and not the alias.
FIELD_ALIASES: dict[str, str] = {"prompt": "instruction"}


def aliases_for(observation_schema: ObservationSchema) -> dict[str, str]:
    """The `FIELD_ALIASES` that apply to this schema (reported in the server metadata)."""
    fields = observation_schema.fields
    return {alias: name for alias, name in FIELD_ALIASES.items() if name in fields and alias not in fields}


def resolve_aliases(obs: Any, aliases: Mapping[str, str]) -> Any:
    """`obs` with each alias key renamed to its field; both present is an error."""
    if not isinstance(obs, dict) or not any(a in obs for a in aliases):
        return obs
    obs = dict(obs)
    for alias, name in aliases.items():
        if alias in obs:
            if name in obs:
                raise SchemaError(f"send either '{name}' or '{alias}' (its openpi name), not both")
            obs[name] = obs.pop(alias)
    return obs


def with_state_field(declared: ObservationSchema, required: bool) -> ObservationSchema:
    """`declared` with a 7-D "state" field the safety gate can use: added when missing,
    given the default value range when it declares none, and required when asked or when
    the policy declares it required."""
    default = default_observation_schema().fields["state"]
    state = declared.fields.get("state", default)
    if state.low is None and state.high is None and state.shape == default.shape:
        state = dataclasses.replace(state, low=default.low, high=default.high)
    # required when asked, or when the policy itself needs it (use_state, a relative action space)
    needed = "state" in declared.fields and declared.fields["state"].required
    return declared.extended({"state": dataclasses.replace(state, required=required or needed)})
