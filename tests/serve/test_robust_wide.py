"""Issue 45, item 1 (and the server's part of item 7): a valid-sized message of millions of
small items must not freeze the server. Decoding is bounded by an item count and runs off
the event loop, so each such request is refused in bounded time while the server keeps
answering /healthz, other clients and its idle timer; numeric limits must be positive; an
array whose shape makes no sense is refused naming the shape."""
import concurrent.futures
import http.client
import time
import urllib.parse

import msgpack
import pytest
from websockets.sync.client import connect

from serve_helpers import ScriptedPolicy, observation
from intentionvla.cli import main
from intentionvla.client import PolicyClient, ServerError, protocol
from intentionvla.serve.server import ServerConfig, ServerThread

pytestmark = pytest.mark.filterwarnings("ignore:connect\\(\\) must be used:DeprecationWarning")

# The report's payload: 15.7 MB, inside every byte limit, 14.7 M small items.
WIDE = msgpack.packb({"image": [[[1] * 14] * 1024] * 1024})


def deep(levels: int) -> bytes:
    """{"image": [[[...]]]} nested `levels` deep, written by hand (msgpack packs 512 at most)."""
    return msgpack.packb({"image": None})[:-1] + b"\x91" * levels + b"\x90"


def healthz_seconds(url: str) -> float:
    parts = urllib.parse.urlparse(url)
    start = time.perf_counter()
    conn = http.client.HTTPConnection(parts.hostname, parts.port, timeout=30)
    conn.request("GET", "/healthz")
    assert conn.getresponse().status == 200
    return time.perf_counter() - start


def send_and_time(url: str, message: bytes) -> tuple[float, str | bytes]:
    with connect(url, compression=None, max_size=None, open_timeout=30) as ws:
        ws.recv(timeout=30)  # metadata
        start = time.perf_counter()
        ws.send(message)
        reply = ws.recv(timeout=60)
        return time.perf_counter() - start, reply


def test_a_wide_message_is_refused_at_once_by_its_item_count():
    start = time.perf_counter()
    with pytest.raises(protocol.ProtocolError, match="more than 65536 list and map items.*numpy arrays"):
        protocol.unpack(WIDE)
    assert time.perf_counter() - start < 0.5  # the whole walk took ~5 s before the bound


def test_wide_clients_get_an_answer_and_the_server_keeps_serving_everyone_else():
    config = ServerConfig(port=0, idle_timeout_s=3.0)  # the report's --idle-timeout 3
    with ServerThread(ScriptedPolicy(), config) as server:
        with concurrent.futures.ThreadPoolExecutor(4) as pool:
            wide = [pool.submit(send_and_time, server.url, WIDE) for _ in range(3)]
            time.sleep(0.3)  # the wide messages are arriving / being decoded now
            health = healthz_seconds(server.url)
            with PolicyClient(server.url, timeout_s=30) as client:
                assert client.infer(observation())["actions"].shape == (4, 7)
                normal = client.last_roundtrip_s
            answers = [f.result(timeout=60) for f in wide]
        for seconds, reply in answers:  # answered, not closed as idle; refused, not decoded
            assert isinstance(reply, str) and "more than 65536 list and map items" in reply, reply[:200]
            assert seconds < 3.0, seconds
        assert health < 1.0 and normal < 2.0, (health, normal)


def test_a_deep_message_is_refused_in_bounded_time(server):
    seconds, reply = send_and_time(server.url, deep(5000))
    assert isinstance(reply, str) and reply.startswith("error: ") and "nested too deeply" in reply
    assert seconds < 1.0


def test_an_absurd_shape_is_named(server):
    array = {b"__ndarray__": True, b"data": b"", b"dtype": "|u1", b"shape": [2**63, 0, 3]}
    message = msgpack.packb({**{k: v for k, v in observation().items() if k != "image"}, "image": array},
                            default=protocol._encode_numpy)
    with PolicyClient(server.url) as client:
        client._ws.send(message)
        reply = client._ws.recv(timeout=10)
    assert isinstance(reply, str) and "(9223372036854775808, 0, 3)" in reply and "policy failed" not in reply
    with PolicyClient(server.url) as client:  # the server is fine
        assert client.infer(observation())["actions"].shape == (4, 7)


@pytest.mark.parametrize("value", ["0", "-1"])
def test_serve_refuses_a_message_limit_that_refuses_everything(tmp_path, capsys, value):
    rc = main(["serve", "--policy", str(tmp_path), "--max-message-bytes", value])
    err = capsys.readouterr().err
    assert rc == 2 and err.startswith("error: max_message_bytes must be a positive") and err.count("\n") == 1, err
    with pytest.raises(ValueError, match="max_message_bytes"):
        ServerConfig(max_message_bytes=int(value))


def test_a_request_error_does_not_end_the_connection():
    with ServerThread(ScriptedPolicy(), ServerConfig(port=0)) as server, PolicyClient(server.url) as client:
        client._ws.send(WIDE)
        assert "list and map items" in client._ws.recv(timeout=10)
        with pytest.raises(ServerError, match="missing required observation key 'instruction'"):
            client.infer({"image": observation()["image"]})
        assert client.infer(observation())["actions"].shape == (4, 7)
