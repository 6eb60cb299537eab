"""Websocket policy server speaking openpi's protocol (so `openpi-client` works unchanged).

Per connection: the server sends one binary msgpack frame of metadata, then answers each
binary msgpack observation frame with one binary reply frame
`{"actions": (H, 7) f32, "reasoning": str, "reasoning_reused": bool, "timing": {..},
"safety": {..}, "server_timing": {"infer_ms", ...}}` (+ "targets" (H, 3) f32 from a
relative policy: the world-frame positions the gated deltas reach, for clients that feed
back the measured position), or with one TEXT frame
`"error: <what was wrong>"` (openpi's convention for a failed request); the connection
stays open after an error. `GET /healthz` answers 200. See docs/serving.md.

Decoding and validating a request run on a small pool of decode threads and inference on
one policy thread (requests from all clients queue in FIFO order), so the event loop only
moves frames: it keeps accepting clients, answering /healthz and keepalive pings and
timing idle connections while a message is decoded or the policy computes, and no two
requests share the policy at once. A message's decoding is bounded (`protocol.DecodeLimits`:
bytes, items, depth, array sizes), so every request is answered or refused in bounded time.
"""
from __future__ import annotations

import asyncio
import concurrent.futures
import hmac
import http
import logging
import os
import threading
import time
import traceback
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
import websockets
from websockets.asyncio.server import ServerConnection, serve
from websockets.http11 import Request, Response

from intentionvla import __version__
from intentionvla.core.policy import check_reply, noise_seed
from intentionvla.client import protocol
from intentionvla.serve import safety, schema

log = logging.getLogger(__name__)
DECODE_THREADS = 2  # requests of different clients decode side by side, off the event loop


class Policy(Protocol):
    """What the server needs: a core.policy.Policy that declares its observation_schema
    (`intentionvla.infer.policy.CheckpointPolicy` does)."""

    observation_schema: Any

    def infer(self, observation: dict[str, Any]) -> dict[str, Any]: ...


@dataclass(frozen=True)
class ServerConfig:
    host: str = "127.0.0.1"
    port: int = 8000  # 0 picks a free port (see `PolicyServer.port`)
    api_key: str | None = None
    debug: bool = False  # send tracebacks to clients
    max_message_bytes: int = 16 * 2**20
    max_connections: int = 32
    idle_timeout_s: float | None = 300.0  # close a connection silent this long (None: never)
    require_state: bool = True  # the workspace box needs the robot's current position
    safety: safety.SafetyLimits = field(default_factory=safety.SafetyLimits)

    def __post_init__(self) -> None:
        timeout = self.idle_timeout_s
        if timeout is not None and not (np.isfinite(timeout) and timeout > 0):
            raise ValueError(f"idle timeout must be a positive number of seconds (None: never), got {timeout}")
        if self.max_connections < 1:
            raise ValueError(f"max_connections must be >= 1, got {self.max_connections}")
        if self.max_message_bytes < 1:  # 0 or less would refuse every request
            raise ValueError(f"max_message_bytes must be a positive number of bytes, got {self.max_message_bytes}")
        if not 0 <= self.port <= 65535:
            raise ValueError(f"port must be in 0..65535 (0: any free port), got {self.port}")

    def decode_limits(self) -> protocol.DecodeLimits:
        return protocol.DecodeLimits(max_message_bytes=self.max_message_bytes)


@dataclass
class ConnectionState:
    """What the server remembers about one client between its requests."""

    last_reasoning: str | None = None
    requests: int = 0
    errors: int = 0
    prev_total_ms: float | None = None
    prev_pack_ms: float | None = None


class RequestError(ValueError):
    """A request the server answers with an error frame (message goes to the client)."""


class PolicyRejected(ValueError):
    """The policy raised ValueError on an observation that passed the schema."""


class PolicyServer:
    def __init__(self, policy: Policy, config: ServerConfig = ServerConfig(),
                 metadata: dict | None = None) -> None:
        self.policy = policy
        self.config = config
        declared, policy_info = schema.split_policy_schema(policy.observation_schema)
        self._schema = schema.with_state_field(declared, config.require_state).extended(schema.CONTROL_FIELDS)
        self._aliases = schema.aliases_for(self._schema)
        self._limits = config.decode_limits()
        self._worker = concurrent.futures.ThreadPoolExecutor(1, thread_name_prefix="policy")
        self._decoder = concurrent.futures.ThreadPoolExecutor(DECODE_THREADS, thread_name_prefix="decode")
        self._connections = 0
        self._server: Any = None
        self.metadata = {
            "server": "intentionvla", "version": __version__,
            "protocol": "openpi msgpack-numpy over websocket",
            "policy": {**policy_info, **(metadata or getattr(policy, "metadata", None) or {})},
            "observation_schema": self._schema.to_json(),
            "control_fields": sorted(schema.CONTROL_FIELDS),
            "field_aliases": self._aliases,
            "idle_timeout_s": config.idle_timeout_s,
            "safety": config.safety.to_json(),
            "max_message_bytes": config.max_message_bytes,
            "auth_required": config.api_key is not None,
        }

    @property
    def port(self) -> int:
        return self._server.sockets[0].getsockname()[1]

    # -- handshake ---------------------------------------------------------------------
    def _process_request(self, connection: ServerConnection, request: Request) -> Response | None:
        if request.path == "/healthz":
            return connection.respond(http.HTTPStatus.OK, "OK\n")
        if self.config.api_key is not None:
            got = request.headers.get("Authorization", "")
            want = f"Api-Key {self.config.api_key}"
            if not hmac.compare_digest(got.encode(), want.encode()):
                return connection.respond(
                    http.HTTPStatus.UNAUTHORIZED,
                    "missing or wrong API key: send the header 'Authorization: Api-Key <key>'\n")
        if self._connections >= self.config.max_connections:
            return connection.respond(http.HTTPStatus.SERVICE_UNAVAILABLE,
                                      f"server is full ({self.config.max_connections} connections)\n")
        # Reserve the slot now, so concurrent handshakes cannot overshoot the limit; it is
        # released when the connection closes, whether or not the handshake completed.
        self._connections += 1
        asyncio.get_running_loop().create_task(self._release_slot(connection))
        return None

    async def _release_slot(self, connection: ServerConnection) -> None:
        await connection.wait_closed()
        self._connections -= 1

    # -- one connection ----------------------------------------------------------------
    async def _handler(self, websocket: ServerConnection) -> None:
        state = ConnectionState()  # its connection slot is held by _process_request
        try:
            await websocket.send(protocol.pack(self.metadata))
            while True:
                try:  # cancelling recv() loses nothing (websockets' guarantee)
                    message = await asyncio.wait_for(websocket.recv(), self.config.idle_timeout_s)
                except TimeoutError:
                    await websocket.close(1000, f"idle for {self.config.idle_timeout_s:g} s")
                    break
                start = time.perf_counter()
                reply = await self._answer(message, state)
                if isinstance(reply, str):
                    state.errors += 1
                await websocket.send(reply)
                state.prev_total_ms = (time.perf_counter() - start) * 1e3
        except websockets.ConnectionClosed:
            pass
        finally:
            log.info("connection from %s closed after %d requests (%d errors)",
                     websocket.remote_address, state.requests + state.errors, state.errors)

    async def _answer(self, message: bytes | str, state: ConnectionState) -> bytes | str:
        """The reply frame for one request: packed bytes, or an error text."""
        try:
            return await self._infer_reply(message, state)
        except (RequestError, protocol.ProtocolError, schema.SchemaError,
                safety.UnsafeActionError) as exc:
            return self._error_text(str(exc), exc)
        except PolicyRejected as exc:
            return self._error_text(f"policy rejected the observation: {exc}", exc)
        except Exception as exc:  # the policy crashed: log here, tell the client briefly
            log.exception("policy failed")
            detail = f": {type(exc).__name__}: {exc}" if self.config.debug else " (see the server log)"
            return self._error_text(f"policy failed{detail}", exc)

    def _error_text(self, message: str, exc: BaseException) -> str:
        text = f"error: {message}"
        if self.config.debug:
            text += "\n" + "".join(traceback.format_exception(exc))
        return text

    async def _infer_reply(self, message: bytes | str, state: ConnectionState) -> bytes:
        if isinstance(message, str):
            raise RequestError("expected a binary msgpack frame, got a text frame")
        loop = asyncio.get_running_loop()
        obs, unpack_s, validate_s = await loop.run_in_executor(self._decoder, self._checked_observation, message)
        # this connection's last reasoning, not the policy's (clients share the policy)
        if obs.get("reasoning") is None and obs.pop("reuse_reasoning", False):
            obs["reasoning"] = state.last_reasoning
        obs.pop("reuse_reasoning", None)
        if obs.get("seed") is None:  # this connection's n-th request, whatever other clients send
            obs["seed"] = noise_seed(0, state.requests)
        result, queue_s, infer_s = await loop.run_in_executor(
            self._worker, _timed_infer, self.policy, obs, time.perf_counter())
        t3 = time.perf_counter()
        state.last_reasoning = result["reasoning"]
        state.requests += 1  # the policy ran: its seed is spent, whatever the gate says
        chunk = result["chunk"]  # the policy's ActionChunk, checked
        if chunk.targets is not None and obs.get("state") is None:
            raise RequestError("this policy predicts position targets: send the robot's 'state'")
        gated, report = safety.gate(chunk, obs.get("state"), self.config.safety)
        reply = {
            "actions": gated.actions,
            "reasoning": state.last_reasoning,
            "reasoning_reused": obs.get("reasoning") is not None,
            "timing": {k: float(v) for k, v in dict(result.get("timing", {})).items()},
            "safety": report.to_json(),
            "server_timing": {
                "unpack_ms": unpack_s * 1e3, "validate_ms": validate_s * 1e3,
                "queue_ms": queue_s * 1e3, "infer_ms": infer_s * 1e3,
                "safety_ms": (time.perf_counter() - t3) * 1e3,
            },
        }
        if gated.targets is not None:
            reply["targets"] = gated.targets  # where the gated deltas lead
        if state.prev_total_ms is not None:
            reply["server_timing"]["prev_total_ms"] = state.prev_total_ms
            reply["server_timing"]["prev_pack_ms"] = state.prev_pack_ms
        t4 = time.perf_counter()
        packed = protocol.pack(reply)
        state.prev_pack_ms = (time.perf_counter() - t4) * 1e3
        return packed

    def _checked_observation(self, message: bytes) -> tuple[dict[str, Any], float, float]:
        """On a decode thread: the decoded, validated observation, seconds decoding, seconds validating."""
        t0 = time.perf_counter()
        obs = protocol.unpack(message, self._limits)
        t1 = time.perf_counter()
        obs = self._schema.validate(schema.resolve_aliases(obs, self._aliases))
        return obs, t1 - t0, time.perf_counter() - t1

    # -- lifecycle ---------------------------------------------------------------------
    async def run(self, ready: threading.Event | None = None,
                  stop: asyncio.Event | None = None) -> None:
        """Serve until `stop` is set (forever when None)."""
        async with serve(self._handler, self.config.host, self.config.port,
                         process_request=self._process_request, compression=None,
                         max_size=self.config.max_message_bytes) as server:
            self._server = server
            log.info("serving on ws://%s:%d", self.config.host, self.port)
            if ready is not None:
                ready.set()
            await (stop.wait() if stop is not None else asyncio.Future())
        self._worker.shutdown(wait=False, cancel_futures=True)
        self._decoder.shutdown(wait=False, cancel_futures=True)


def _timed_infer(policy: Policy, observation: dict, submitted: float) -> tuple[dict, float, float]:
    """Runs on the worker thread: (checked reply, seconds queued, seconds inferring)."""
    start = time.perf_counter()
    try:
        result = policy.infer(observation)
    except ValueError as exc:  # the policy's own input check (e.g. an empty instruction)
        raise PolicyRejected(str(exc)) from exc
    except (StopIteration, StopAsyncIteration) as exc:
        # An asyncio future cannot carry these: the request would never be answered.
        raise RuntimeError(f"{type(exc).__name__} {exc}".strip()) from exc
    try:
        result = check_reply(result)
    except ValueError as exc:  # a NaN chunk or a bad shape: no command leaves the server
        raise safety.UnsafeActionError(str(exc)) from exc
    return result, start - submitted, time.perf_counter() - start


def checkpoint_metadata(path: str | os.PathLike) -> dict[str, Any]:
    """What a server of the checkpoint at `path` tells clients beside the policy's schema (the
    metadata's "policy" section): `steps_per_chunk`, the actions to execute from each chunk
    before asking again, as its recipe measured them (None: the whole chunk)."""
    from intentionvla.core.execution import checkpoint_steps_per_chunk

    return {"steps_per_chunk": checkpoint_steps_per_chunk(path)}


class ServerThread:
    """A `PolicyServer` on a background thread with its own event loop (tests, benchmarks,
    in-process demos). Use as a context manager; `url` is ws://host:port."""

    def __init__(self, policy: Policy, config: ServerConfig = ServerConfig(port=0),
                 metadata: dict | None = None) -> None:
        self.server = PolicyServer(policy, config, metadata)
        self._ready = threading.Event()
        self._loop: asyncio.AbstractEventLoop | None = None
        self._stop: asyncio.Event | None = None
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, name="policy-server", daemon=True)

    def _run(self) -> None:
        async def main() -> None:
            self._loop, self._stop = asyncio.get_running_loop(), asyncio.Event()
            await self.server.run(self._ready, self._stop)
        try:
            asyncio.run(main())
        except BaseException as exc:  # surfaced by start()
            self._error = exc
            self._ready.set()

    def start(self, timeout: float = 10.0) -> "ServerThread":
        self._thread.start()
        if not self._ready.wait(timeout) or self._error is not None:
            raise RuntimeError(f"policy server did not start: {self._error!r}")
        return self

    @property
    def url(self) -> str:
        return f"ws://{self.server.config.host}:{self.server.port}"

    def stop(self) -> None:
        if self._loop is not None and self._stop is not None:
            self._loop.call_soon_threadsafe(self._stop.set)
        self._thread.join(timeout=10)

    def __enter__(self) -> "ServerThread":
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()
