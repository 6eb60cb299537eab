"""Wire format: msgpack with numpy arrays, byte-compatible with `openpi-client`.

An array travels as the map ``{b"__ndarray__": True, b"data": <raw bytes>,
b"dtype": dtype.str, b"shape": [..]}`` and a numpy scalar as ``{b"__npgeneric__": True,
b"data": <python value>, b"dtype": dtype.str}``; everything else is plain msgpack.

`unpack` is the hardened side: it never executes anything (no pickle, no ext types),
bounds the message size, nesting depth, container lengths, the items of all lists and
maps together (counted while msgpack builds them, so a wide message of millions of small
items is refused after the first `max_items`, in about a millisecond) and array sizes,
accepts only boolean / integer / float dtypes, and turns every malformed input into a
`ProtocolError` that says what was wrong.
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass
from typing import Any

import msgpack
import numpy as np

_ARRAY_KEY = b"__ndarray__"
_SCALAR_KEY = b"__npgeneric__"
_ARRAY_FIELDS = frozenset({_ARRAY_KEY, b"data", b"dtype", b"shape"})
_SCALAR_FIELDS = frozenset({_SCALAR_KEY, b"data", b"dtype"})
# numpy dtype.str of a bool / signed / unsigned / float type, e.g. "<f4", "|u1", "|b1".
_DTYPE_RE = re.compile(r"^[<>|=](b1|i[1248]|u[1248]|f[248])$")


class ProtocolError(ValueError):
    """A message that is not valid msgpack-numpy or breaks a decoding limit."""


@dataclass(frozen=True)
class DecodeLimits:
    """Bounds applied while decoding one message (defaults fit a 224px robot frame)."""

    max_message_bytes: int = 16 * 2**20
    max_depth: int = 8  # nesting of maps/lists; an array counts as one level
    max_container_len: int = 1024  # items in one map or list
    # items of all maps and lists of one message together (an ndarray's map counts 4): an
    # observation is a few fields, its images and arrays travel as ndarrays, never as lists
    max_items: int = 2**16
    max_array_elements: int = 4 * 2**20  # elements in one array (4 M = 1024x1024x4)
    max_array_ndim: int = 8
    max_string_bytes: int = 2**16


DEFAULT_LIMITS = DecodeLimits()


def _encode_numpy(obj: Any) -> Any:
    """msgpack `default` hook: numpy arrays and scalars to openpi's marker maps."""
    if isinstance(obj, (np.ndarray, np.generic)):
        if obj.dtype.kind not in "biuf":
            raise TypeError(f"cannot send numpy dtype {obj.dtype}: only bool/int/uint/float")
        if isinstance(obj, np.ndarray):
            return {
                _ARRAY_KEY: True,
                b"data": np.ascontiguousarray(obj).tobytes(),
                b"dtype": obj.dtype.str,
                b"shape": list(obj.shape),
            }
        return {_SCALAR_KEY: True, b"data": obj.item(), b"dtype": obj.dtype.str}
    raise TypeError(f"cannot send a value of type {type(obj).__name__}")


def pack(obj: Any) -> bytes:
    """Encode `obj` (dicts, lists, str, numbers, bytes, numpy arrays/scalars) to bytes."""
    return msgpack.packb(obj, default=_encode_numpy, use_bin_type=True)


def _reject_ext(code: int, data: bytes) -> Any:
    raise ProtocolError(f"msgpack extension type {code} is not accepted")


class _ItemBudget:
    """msgpack's list/object hook: counts the items of each container as it is built and
    stops the decode once the message's lists and maps hold more than `limit` together."""

    def __init__(self, limit: int) -> None:
        self.limit, self.left = limit, limit

    def __call__(self, container: Any) -> Any:
        self.left -= len(container)
        if self.left < 0:
            raise ProtocolError(
                f"message holds more than {self.limit} list and map items: send images and other "
                "arrays as numpy arrays (msgpack-numpy), not as nested lists")
        return container


def unpack(data: bytes, limits: DecodeLimits = DEFAULT_LIMITS) -> Any:
    """Decode one message; raise `ProtocolError` naming the problem on any bad input."""
    if not isinstance(data, (bytes, bytearray, memoryview)):
        raise ProtocolError(f"expected a binary frame, got {type(data).__name__}")
    if len(data) > limits.max_message_bytes:
        raise ProtocolError(
            f"message is {len(data)} bytes, over the limit of {limits.max_message_bytes}"
        )
    budget = _ItemBudget(limits.max_items)
    try:
        raw = msgpack.unpackb(
            data,
            list_hook=budget,
            object_hook=budget,
            raw=False,
            use_list=True,
            strict_map_key=True,
            ext_hook=_reject_ext,
            timestamp=0,  # a timestamp arrives as msgpack.Timestamp and is rejected below
            max_str_len=limits.max_string_bytes,
            max_bin_len=limits.max_message_bytes,
            max_array_len=limits.max_container_len,
            max_map_len=limits.max_container_len,
        )
    except ProtocolError:
        raise
    except msgpack.StackError:
        raise ProtocolError("message is nested too deeply") from None
    except msgpack.ExtraData:
        raise ProtocolError("malformed msgpack: extra bytes after the message") from None
    except UnicodeDecodeError:
        raise ProtocolError("malformed msgpack: a string is not valid UTF-8") from None
    except (ValueError, TypeError, msgpack.FormatError) as exc:
        detail = str(exc) or type(exc).__name__
        if "incomplete" in detail:
            detail = "truncated message (incomplete input)"
        elif "exceeds max_" in detail:  # msgpack's own length limits
            detail = (f"a string, list or map is too long ({detail}; limits: "
                      f"{limits.max_container_len} items, {limits.max_string_bytes} string bytes)")
        raise ProtocolError(f"malformed msgpack: {detail}") from None
    return _decode(raw, limits, depth=0, path="message")


def _decode(obj: Any, limits: DecodeLimits, depth: int, path: str) -> Any:
    """Walk the raw msgpack tree: check depth, rebuild arrays, reject foreign types."""
    if depth > limits.max_depth:
        raise ProtocolError(f"{path}: nested deeper than {limits.max_depth} levels")
    if obj is None or isinstance(obj, (bool, int, str, bytes)):
        return obj
    if isinstance(obj, float):
        return obj
    if isinstance(obj, list):
        return [_decode(v, limits, depth + 1, f"{path}[{i}]") for i, v in enumerate(obj)]
    if isinstance(obj, dict):
        if _ARRAY_KEY in obj:
            return _decode_array(obj, limits, path)
        if _SCALAR_KEY in obj:
            return _decode_scalar(obj, path)
        out = {}
        for key, value in obj.items():
            if not isinstance(key, str):
                raise ProtocolError(f"{path}: map keys must be strings, got {key!r:.40}")
            out[key] = _decode(value, limits, depth + 1, f"{path}.{key}" if depth else key)
        return out
    raise ProtocolError(f"{path}: unsupported msgpack value of type {type(obj).__name__}")


def _parse_dtype(value: Any, path: str) -> np.dtype:
    if isinstance(value, bytes):
        value = value.decode("ascii", "replace")
    if not isinstance(value, str) or not _DTYPE_RE.match(value):
        raise ProtocolError(
            f"{path}: dtype {value!r:.40} is not accepted (only bool, int8-64, uint8-64, "
            "float16-64 in numpy dtype.str form such as '<f4')"
        )
    return np.dtype(value)


def _decode_array(obj: dict, limits: DecodeLimits, path: str) -> np.ndarray:
    if set(obj) != _ARRAY_FIELDS or obj[_ARRAY_KEY] is not True:
        raise ProtocolError(f"{path}: an ndarray needs exactly the fields __ndarray__, data, dtype, shape")
    dtype = _parse_dtype(obj[b"dtype"], path)
    shape, buf = obj[b"shape"], obj[b"data"]
    if not isinstance(shape, list) or len(shape) > limits.max_array_ndim or not all(
        type(n) is int and n >= 0 for n in shape
    ):
        raise ProtocolError(
            f"{path}: shape must be a list of at most {limits.max_array_ndim} non-negative ints"
        )
    if any(n > limits.max_array_elements for n in shape):  # e.g. (2**63, 0, 3): no elements, no sense
        raise ProtocolError(
            f"{path}: array of shape {tuple(shape)} has a dimension over the limit of "
            f"{limits.max_array_elements}"
        )
    count = math.prod(shape)
    if count > limits.max_array_elements:
        raise ProtocolError(
            f"{path}: array of shape {tuple(shape)} has {count} elements, over the limit of "
            f"{limits.max_array_elements}"
        )
    if not isinstance(buf, bytes) or len(buf) != count * dtype.itemsize:
        size = len(buf) if isinstance(buf, bytes) else type(buf).__name__
        raise ProtocolError(
            f"{path}: data holds {size} bytes, shape {tuple(shape)} of {dtype} needs "
            f"{count * dtype.itemsize}"
        )
    # Copy into a writable, native-byte-order array (the buffer is the message's).
    return np.frombuffer(buf, dtype=dtype).reshape(shape).astype(dtype.newbyteorder("="))


def _decode_scalar(obj: dict, path: str) -> np.generic:
    if set(obj) != _SCALAR_FIELDS or obj[_SCALAR_KEY] is not True:
        raise ProtocolError(f"{path}: a numpy scalar needs exactly the fields __npgeneric__, data, dtype")
    dtype = _parse_dtype(obj[b"dtype"], path)
    value = obj[b"data"]
    if type(value) not in (bool, int, float):
        raise ProtocolError(f"{path}: numpy scalar data must be a number, got {type(value).__name__}")
    try:
        return dtype.type(value)
    except (OverflowError, ValueError, TypeError) as exc:
        raise ProtocolError(f"{path}: {value!r} does not fit dtype {dtype}: {exc}") from None
