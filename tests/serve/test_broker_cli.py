"""The action-chunk broker's refresh policy against a live server, and the CLI wiring."""
import argparse

import pytest

from serve_helpers import observation
from intentionvla.serve import cli, rollout
from intentionvla.serve.broker import ChunkBroker
from intentionvla.serve.client import PolicyClient


@pytest.mark.parametrize("steps_per_chunk, refresh_every, requests, fresh", [
    (None, None, 3, 3),  # 12 steps / 4-action chunks, fresh reasoning each chunk
    (2, None, 6, 6),
    (2, 4, 6, 3),  # reuse in between: fresh at steps 0, 4, 8
    (4, 8, 3, 2),
])
def test_refresh_policy_controls_decoding(server, policy, steps_per_chunk, refresh_every, requests, fresh):
    with PolicyClient(server.url) as client:
        broker = ChunkBroker(client, steps_per_chunk, refresh_every)
        actions = [broker.act(observation()) for _ in range(12)]
    assert all(a.shape == (7,) for a in actions)
    assert broker.stats.requests == requests == len(policy.calls)
    assert broker.stats.fresh_reasonings == fresh
    assert sum(c["reasoning"] is None for c in policy.calls) == fresh  # the policy decoded only then
    assert len(set(broker.stats.reasonings)) == fresh


def test_broker_rejects_bad_settings(server):
    with PolicyClient(server.url) as client:
        with pytest.raises(ValueError, match="steps_per_chunk"):
            ChunkBroker(client, steps_per_chunk=0)
        with pytest.raises(ValueError, match="refresh_every"):
            ChunkBroker(client, refresh_every=0)


def test_cli_parses_serve_and_rollout_arguments():
    parser = argparse.ArgumentParser()
    sub = parser.add_subparsers()
    cli.register(sub)
    args = parser.parse_args(["serve", "--policy", "ckpt", "--api-key", "k", "--workspace", "0,-1,0,1,1,1"])
    assert args.host == "127.0.0.1" and args.port == 8000 and args.func is cli.run_serve
    limits = cli.safety_limits(args)
    assert limits.workspace_low == (0, -1, 0) and limits.workspace_high == (1, 1, 1)
    with pytest.raises(SystemExit):
        parser.parse_args(["serve", "--policy", "c", "--workspace", "0,1"])
    with pytest.raises(FileNotFoundError, match="checkpoint directory not found"):
        cli.run_serve(parser.parse_args(["serve", "--policy", "/nonexistent/ckpt"]))
    rp = argparse.ArgumentParser()
    rollout.add_arguments(rp)
    r = rp.parse_args(["--server", "ws://127.0.0.1:1", "--task", "t", "--refresh-every", "8"])
    assert r.refresh_every == 8 and r.steps_per_chunk is None and r.seed == 0


def test_client_reports_unreachable_server():
    with pytest.raises(ConnectionError, match="cannot reach"):
        PolicyClient("ws://127.0.0.1:9", timeout_s=2)
    with pytest.raises(ValueError, match="ws://"):
        PolicyClient("http://127.0.0.1:9")
