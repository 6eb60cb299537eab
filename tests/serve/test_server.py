"""The websocket server against the real openpi-client and against hostile clients."""
import concurrent.futures
import http.client
import time
import urllib.parse

import msgpack
import numpy as np
import pytest
import websockets
from openpi_client.websocket_client_policy import WebsocketClientPolicy
from websockets.sync.client import connect

from serve_helpers import ScriptedPolicy, observation
from intentionvla.client import PolicyClient, ServerError
from intentionvla.client.protocol import pack
from intentionvla.serve.safety import SafetyLimits
from intentionvla.serve.server import ServerConfig, ServerThread

# openpi-client 0.1.2 connects without a context manager; websockets 17 warns about it.
pytestmark = pytest.mark.filterwarnings("ignore:connect\\(\\) must be used:DeprecationWarning")


def healthz(url: str) -> int:
    parts = urllib.parse.urlparse(url)
    conn = http.client.HTTPConnection(parts.hostname, parts.port, timeout=5)
    conn.request("GET", "/healthz")
    return conn.getresponse().status


def test_openpi_client_round_trip(server, policy):
    client = WebsocketClientPolicy(server.url)
    meta = client.get_server_metadata()
    assert meta["server"] == "intentionvla" and "image" in meta["observation_schema"]
    reply = client.infer(observation(pixel=255))
    assert reply["actions"].shape == (4, 7) and reply["actions"].dtype == np.float32
    assert np.allclose(reply["actions"][:, 6], 1.0) and reply["reasoning"] == "move to the cup #1"
    assert reply["server_timing"]["infer_ms"] >= 0 and "decode_s" in reply["timing"]
    second = client.infer(observation())
    assert "prev_total_ms" in second["server_timing"]
    assert policy.calls[0]["state"].dtype == np.float32
    assert healthz(server.url) == 200


def test_reasoning_reuse_is_per_connection(server, policy):
    a, b = PolicyClient(server.url), PolicyClient(server.url)
    first = a.infer(observation())
    reused = a.infer(observation(reuse_reasoning=True))
    assert reused["reasoning"] == first["reasoning"] and reused["reasoning_reused"]
    assert policy.calls[-1]["reasoning"] == first["reasoning"]
    fresh_b = b.infer(observation(reuse_reasoning=True))  # b has no reasoning yet: decode
    assert not fresh_b["reasoning_reused"] and policy.calls[-1]["reasoning"] is None
    given = a.infer(observation(reasoning="move left to the cup"))
    assert given["reasoning"] == "move left to the cup" and given["reasoning_reused"]


def raw_connection(url):
    ws = connect(url, compression=None, max_size=None, legacy=True)
    ws.recv()  # metadata
    return ws


HOSTILE = [
    ("text frame", "hello", "expected a binary msgpack frame"),
    ("truncated", pack(observation())[:-10], "truncated"),
    ("not a map", pack([1, 2, 3]), "observation must be a map"),
    ("wrong type", pack(observation(image="an image")), "'image' must be a numpy array"),
    ("wrong dtype", pack(observation(image=np.zeros((8, 8, 3), np.float64))), "'image' has dtype float64"),
    ("huge array claim", msgpack.packb({"image": {b"__ndarray__": True, b"data": b"",
                                                  b"dtype": "|u1", b"shape": [50000, 50000, 3]}}),
     "over the limit"),
    ("object dtype", msgpack.packb({"image": {b"__ndarray__": True, b"data": b"\0" * 8,
                                              b"dtype": "|O", b"shape": [1]}}), "dtype '|O' is not accepted"),
    ("unknown key", pack(observation(imgae=np.zeros(3, np.uint8))), "unknown observation key"),
    ("NaN state", pack(observation(state=np.full(7, np.nan, np.float32))), "'state' contains NaN"),
    ("Inf state", pack(observation(state=np.array([0, 0, np.inf, 0, 0, 0, 1], np.float32))), "NaN or Inf"),
    ("missing key", pack({"image": np.zeros((8, 8, 3), np.uint8)}), "missing required observation key 'instruction'"),
    ("reuse not bool", pack(observation(reuse_reasoning="yes")), "'reuse_reasoning' must be a boolean"),
]


def test_hostile_requests_get_clear_errors_and_the_connection_stays_usable(server, policy):
    ws = raw_connection(server.url)
    for name, message, words in HOSTILE:
        ws.send(message)
        reply = ws.recv(timeout=10)
        assert isinstance(reply, str), name
        assert reply.startswith("error: ") and words in reply, (name, reply)
        assert "Traceback" not in reply, name
    ws.send(pack(observation()))
    assert isinstance(ws.recv(timeout=10), bytes)  # still serving this connection
    assert len(policy.calls) == 1  # no hostile request reached the policy


def test_oversize_frame_closes_that_connection_only(server):
    ws = raw_connection(server.url)
    ws.send(b"\0" * (2**20 + 1))  # the fixture's limit is 1 MiB
    with pytest.raises(websockets.ConnectionClosed) as closed:
        ws.recv(timeout=10)
    assert closed.value.rcvd.code == 1009  # "message too big"
    assert PolicyClient(server.url).infer(observation())["actions"].shape == (4, 7)


def test_api_key_is_required_when_set():
    with ServerThread(ScriptedPolicy(), ServerConfig(port=0, api_key="s3cret")) as server:
        for key in (None, "wrong"):
            with pytest.raises(websockets.InvalidStatus) as refused:
                WebsocketClientPolicy(server.url, api_key=key)
            assert refused.value.response.status_code == 401
        with pytest.raises(ConnectionError, match="401.*Api-Key"):
            PolicyClient(server.url)
        assert WebsocketClientPolicy(server.url, api_key="s3cret").infer(observation())["actions"].shape == (4, 7)
        assert healthz(server.url) == 200


def test_connections_over_the_limit_are_refused():
    with ServerThread(ScriptedPolicy(), ServerConfig(port=0, max_connections=1)) as server:
        with PolicyClient(server.url):
            with pytest.raises(ConnectionError, match="503.*server is full"):
                PolicyClient(server.url)
        for _ in range(50):  # the slot frees once the server has finished the closed connection
            try:
                assert PolicyClient(server.url).metadata["server"] == "intentionvla"
                break
            except ConnectionError:
                time.sleep(0.05)
        else:
            pytest.fail("the connection slot was never freed")


class NaNPolicy(ScriptedPolicy):
    def infer(self, observation):
        return {"actions": np.full((4, 7), np.nan, np.float32), "reasoning": "move up to the cup"}


class CrashingPolicy(ScriptedPolicy):
    def infer(self, observation):
        raise RuntimeError("CUDA out of memory (pretend)")


@pytest.mark.parametrize("debug", [False, True])
def test_nan_and_crashing_policies_yield_errors_never_commands(debug):
    crash_words = "policy failed: RuntimeError" if debug else r"policy failed \(see the server log\)"
    for policy, words in ((NaNPolicy(), "non-finite action"), (CrashingPolicy(), crash_words)):
        with ServerThread(policy, ServerConfig(port=0, debug=debug)) as server:
            client = PolicyClient(server.url)
            for _ in range(2):  # the connection survives the error
                with pytest.raises(ServerError, match=words) as err:
                    client.infer(observation())
                assert ("Traceback" in str(err.value)) == debug
                # without --debug the client learns nothing of the server's internals
                assert ("CUDA" in str(err.value)) == (debug and isinstance(policy, CrashingPolicy))


def test_concurrent_clients_get_their_own_answers_and_the_loop_stays_responsive():
    policy = ScriptedPolicy(delay_s=0.05)
    with ServerThread(policy, ServerConfig(port=0)) as server:
        def run_client(pixel: int) -> list[float]:
            with PolicyClient(server.url) as client:
                return [float(client.infer(observation(pixel=pixel))["actions"][0, 6]) for _ in range(3)]

        with concurrent.futures.ThreadPoolExecutor(4) as pool:
            futures = {p: pool.submit(run_client, p) for p in (0, 51, 102, 255)}
            time.sleep(0.1)
            start = time.perf_counter()
            assert healthz(server.url) == 200  # answered while inference is queued
            health_s = time.perf_counter() - start
            results = {p: f.result(timeout=30) for p, f in futures.items()}
    for pixel, grippers in results.items():
        assert grippers == pytest.approx([pixel / 255.0] * 3)
    assert not policy.overlapped and len(policy.calls) == 12
    assert health_s < 0.5


def test_bounded_load_zero_errors():
    clients, requests = 4, 25
    with ServerThread(ScriptedPolicy(), ServerConfig(port=0)) as server:
        def run_client(i: int) -> list[float]:
            times = []
            with PolicyClient(server.url) as client:
                for _ in range(requests):
                    reply = client.infer(observation(pixel=i))
                    assert reply["actions"].shape == (4, 7)
                    times.append(client.last_roundtrip_s)
            return times

        with concurrent.futures.ThreadPoolExecutor(clients) as pool:
            times = np.concatenate(list(pool.map(run_client, range(clients))))
    assert len(times) == clients * requests
    p50, p95, p99 = np.percentile(times, [50, 95, 99]) * 1e3
    print(f"\nload: {clients} clients x {requests} requests, 0 errors, "
          f"round trip p50 {p50:.2f} ms, p95 {p95:.2f} ms, p99 {p99:.2f} ms")


class FarTargetPolicy(ScriptedPolicy):
    """A relative policy whose targets leap 10 cm a step and leave the workspace."""

    def infer(self, observation):
        state = observation["state"]
        targets = state[:3] + np.outer(np.arange(1, 5), [0.1, 0.0, 0.2]).astype(np.float32)  # (4, 3)
        deltas = np.diff(targets, axis=0, prepend=state[None, :3]).astype(np.float32)
        actions = np.concatenate([deltas, np.zeros((4, 3), np.float32), np.ones((4, 1), np.float32)], axis=1)
        return {"actions": actions, "targets": targets, "reasoning": "far"}


def test_targets_obey_the_gate_as_the_deltas_do():
    """A client that tracks the reply's targets gets the gated path: per-step limits and the
    workspace box hold for the targets too (they are where the gated deltas lead)."""
    limits = SafetyLimits()
    with ServerThread(FarTargetPolicy(), ServerConfig(port=0, safety=limits)) as server, \
            PolicyClient(server.url) as client:
        sent = observation()
        reply = client.infer(sent)
    steps = np.diff(reply["targets"], axis=0, prepend=sent["state"][None, :3])
    assert np.abs(steps).max() <= limits.max_delta_pos + 1e-6
    assert (reply["targets"] <= np.asarray(limits.workspace_high) + 1e-6).all()
    np.testing.assert_allclose(steps, reply["actions"][:, :3], atol=1e-6)
