"""Wire format: byte-compatible with openpi-client, and a decoder that only ever raises
ProtocolError on hostile input."""
import msgpack
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from openpi_client import msgpack_numpy as openpi

from intentionvla.client.protocol import DecodeLimits, ProtocolError, pack, unpack

DTYPES = ["bool", "uint8", "int8", "int16", "int32", "int64", "uint16", "uint32", "uint64",
          "float16", "float32", "float64"]


def sample() -> dict:
    return {"image": np.arange(2 * 3 * 3, dtype=np.uint8).reshape(2, 3, 3),
            "state": np.linspace(-1, 1, 7, dtype=np.float32), "prompt": "pick the cup",
            "nested": {"list": [1, 2.5, None, True], "scalar": np.float32(0.5)}}


def assert_same(a, b):
    if isinstance(a, dict):
        assert set(a) == set(b)
        for k in a:
            assert_same(a[k], b[k])
    elif isinstance(a, np.ndarray):
        assert b.dtype == a.dtype and b.shape == a.shape and np.array_equal(a, b)
    elif isinstance(a, np.generic):
        assert type(a) is type(b) and a == b
    else:
        assert a == b


def test_openpi_reads_what_we_pack_and_we_read_what_openpi_packs():
    obs = sample()
    assert_same(obs, openpi.unpackb(pack(obs)))
    assert_same(obs, unpack(openpi.packb(obs)))
    assert pack(obs) == openpi.packb(obs)  # the very same bytes


def test_decoded_arrays_are_writable_native_copies():
    big_endian = np.arange(4, dtype=">f4")
    out = unpack(pack({"a": big_endian}))["a"]
    assert out.dtype == np.float32 and out.flags.writeable and np.array_equal(out, big_endian)


def raw_array(dtype=b"<f4", shape=(2,), data=b"\0" * 8, **extra) -> bytes:
    return msgpack.packb({"x": {b"__ndarray__": True, b"data": data, b"dtype": dtype,
                                b"shape": list(shape), **extra}})


@pytest.mark.parametrize("message, words", [
    (raw_array(dtype=b"|O", data=b"\0" * 16), "dtype"),
    (raw_array(dtype=b"<c8", data=b"\0" * 16), "dtype"),
    (raw_array(dtype=b"|V8", data=b"\0" * 16), "dtype"),
    (raw_array(dtype="<f4"), None),  # dtype as str is fine (accepted), see below
    (raw_array(data=b"\0" * 7), "needs 8"),
    (raw_array(shape=(-1,)), "non-negative"),
    (raw_array(shape=(10**6, 10**6)), "over the limit"),
    (raw_array(shape=(1,) * 9, data=b"\0" * 4), "at most 8"),
    (raw_array(evil=b"x"), "exactly the fields"),
    (msgpack.packb({"x": {b"__npgeneric__": True, b"data": 300, b"dtype": b"|u1"}}), "does not fit"),
    (msgpack.packb({"x": {b"__npgeneric__": True, b"data": "s", b"dtype": b"<f4"}}), "must be a number"),
    (pack(sample())[:-3], "truncated"),
    (pack(sample()) + b"\x00", "extra bytes"),
    (b"\xc1", "malformed"),
    (msgpack.packb(msgpack.ExtType(5, b"abc")), "extension type"),
    (msgpack.packb({"t": msgpack.Timestamp(1)}), "unsupported"),
    (msgpack.packb({1: 2}), "map key"),
    (msgpack.packb({b"k": 2}), "map keys must be strings"),
    (b"\xa3\xff\xfe\xfd", "UTF-8"),
    (msgpack.packb(list(range(2000))), "too long"),
])
def test_hostile_messages_raise_a_clear_protocol_error(message, words):
    if words is None:
        unpack(message)
        return
    with pytest.raises(ProtocolError, match=words):
        unpack(message)


def test_depth_and_size_limits():
    deep = 1
    for _ in range(20):
        deep = [deep]
    with pytest.raises(ProtocolError, match="nested"):
        unpack(msgpack.packb(deep))
    very_deep = b"\x91" * 100_000 + b"\xc0"
    with pytest.raises(ProtocolError, match="nested"):
        unpack(very_deep)
    with pytest.raises(ProtocolError, match="over the limit of 100"):
        unpack(b"\0" * 101, DecodeLimits(max_message_bytes=100))
    with pytest.raises(ProtocolError, match="binary frame"):
        unpack("text")


def test_pack_refuses_object_arrays():
    with pytest.raises(TypeError, match="dtype"):
        pack({"x": np.array([object()])})


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=256))
def test_fuzz_random_bytes_only_raise_protocol_error(data):
    try:
        unpack(data)
    except ProtocolError:
        pass


leaf = st.one_of(st.none(), st.booleans(), st.integers(-2**63, 2**64 - 1), st.floats(),
                 st.text(max_size=8), st.binary(max_size=16))
marker_field = st.sampled_from([b"__ndarray__", b"__npgeneric__", b"data", b"dtype", b"shape"])
markerish = st.dictionaries(marker_field, st.one_of(leaf, st.lists(st.integers(-3, 9), max_size=4),
                                                    st.sampled_from([b"<f4", b"|u1", "<i8", b"|O", b"|b1"])),
                            max_size=5)
tree = st.recursive(st.one_of(leaf, markerish),
                    lambda c: st.one_of(st.lists(c, max_size=4),
                                        st.dictionaries(st.one_of(st.text(max_size=4), st.binary(max_size=4)),
                                                        c, max_size=4)),
                    max_leaves=20)


@settings(max_examples=300, deadline=None)
@given(tree)
def test_fuzz_structured_messages_only_raise_protocol_error(obj):
    message = msgpack.packb(obj, use_bin_type=True)
    try:
        out = unpack(message)
    except ProtocolError:
        return
    assert out is None or isinstance(out, (bool, int, float, str, bytes, list, dict, np.ndarray, np.generic))


@settings(max_examples=100, deadline=None)
@given(st.sampled_from(DTYPES), st.lists(st.integers(0, 5), max_size=4), st.randoms())
def test_fuzz_array_round_trip_with_openpi(dtype, shape, rnd):
    array = np.frombuffer(rnd.randbytes(int(np.prod(shape)) * np.dtype(dtype).itemsize),
                          dtype=np.uint8).view(dtype).reshape(shape) if dtype != "bool" else \
        np.array([rnd.random() < 0.5 for _ in range(int(np.prod(shape)))], bool).reshape(shape)
    ours = unpack(openpi.packb({"a": array}))["a"]
    theirs = openpi.unpackb(pack({"a": array}))["a"]
    for got in (ours, theirs):
        assert got.dtype == array.dtype and got.shape == array.shape
        assert got.tobytes() == array.tobytes()
