"""Fixtures for the serve tests: a scripted policy served on a free 127.0.0.1 port."""
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))  # serve_helpers (pytest uses importlib mode)

from serve_helpers import ScriptedPolicy  # noqa: E402
from intentionvla.serve.server import ServerConfig, ServerThread  # noqa: E402


@pytest.fixture
def policy() -> ScriptedPolicy:
    return ScriptedPolicy()


@pytest.fixture
def server(policy):
    with ServerThread(policy, ServerConfig(port=0, max_message_bytes=2**20)) as running:
        yield running
