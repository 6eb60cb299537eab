"""The client side of the policy server, importable without the server: `PolicyClient`
(a synchronous websocket client, openpi-compatible) and the wire format both sides share
(`protocol`: msgpack with numpy arrays, hardened decoding). See docs/serving.md.

    from intentionvla.client import PolicyClient
"""
from intentionvla.client.websocket import PolicyClient, ServerError

__all__ = ["PolicyClient", "ServerError"]
