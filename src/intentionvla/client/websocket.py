"""A small synchronous client for the policy server (the same wire format as
`openpi_client.websocket_client_policy.WebsocketClientPolicy`, plus clear errors,
timeouts and client-side round-trip timing)."""
from __future__ import annotations

import time
from typing import Any

import websockets
from websockets.sync.client import connect

from intentionvla.client import protocol


class ServerError(RuntimeError):
    """The server answered a request with an error frame."""


class PolicyClient:
    def __init__(self, url: str, api_key: str | None = None, timeout_s: float = 30.0) -> None:
        if not url.startswith(("ws://", "wss://")):
            raise ValueError(f"server address must look like ws://HOST:PORT, got {url!r}")
        headers = {"Authorization": f"Api-Key {api_key}"} if api_key else None
        self.timeout_s = timeout_s
        try:
            self._ws = connect(url, additional_headers=headers, compression=None,
                               max_size=None, open_timeout=timeout_s, legacy=True)
        except websockets.InvalidStatus as exc:
            status = exc.response.status_code
            body = exc.response.body.decode("utf-8", "replace").strip()
            raise ConnectionError(f"server at {url} refused the connection ({status}): {body}") from None
        except OSError as exc:
            raise ConnectionError(f"cannot reach a policy server at {url}: {exc}") from None
        self.metadata: dict = protocol.unpack(self._ws.recv(timeout=timeout_s))
        self.last_roundtrip_s = 0.0

    def infer(self, obs: dict[str, Any]) -> dict[str, Any]:
        """Send one observation, return the decoded reply; `ServerError` on an error frame."""
        start = time.perf_counter()
        self._ws.send(protocol.pack(obs))
        reply = self._ws.recv(timeout=self.timeout_s)
        self.last_roundtrip_s = time.perf_counter() - start
        if isinstance(reply, str):
            raise ServerError(reply)
        return protocol.unpack(reply, protocol.DecodeLimits(max_message_bytes=2**31))

    def close(self) -> None:
        self._ws.close()

    def __enter__(self) -> "PolicyClient":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
