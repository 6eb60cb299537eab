"""Closed loop over the network: the real simulator driven through the server by eval's own
episode loop and chunk executor (`sim rollout`), and the serve CLI's wiring."""
import json

import numpy as np
import pytest

from serve_helpers import ScriptedPolicy, observation
from intentionvla.eval import rollout
from intentionvla.eval.execution import ActionScheduler
from intentionvla.eval.remote import RemotePolicy
from intentionvla.serve import cli
from intentionvla.client import PolicyClient
from intentionvla.core.run_config import parse as parse_config
from intentionvla.serve.server import ServerConfig, ServerThread

TARGET = np.array([0.30, 0.08, 0.12])


class GoToPolicy(ScriptedPolicy):
    """Plans a chunk that walks the end effector from the observed state to TARGET."""

    def infer(self, observation):
        state, reasoning = observation["state"], observation.get("reasoning")
        self.calls.append({"reasoning": reasoning, "state": state})
        pos, chunk = state[:3].astype(np.float64), np.zeros((8, 7), np.float32)
        for step in chunk:
            step[:3] = np.clip(TARGET - pos, -0.05, 0.05)  # beyond the server's 3 cm limit
            pos = pos + np.clip(step[:3], -0.03, 0.03)
            step[6] = 1.0
        return {"actions": chunk, "reasoning": reasoning or f"move to the target #{len(self.calls)}",
                "timing": {"decode_s": 0.0}}


def parse(url, *extra):
    return parse_config(rollout.RolloutConfig, ["--server", url, "--task", "phone_on_moving_hand", "--seed", "1", *extra],
                        "intentionvla sim rollout")


def test_rollout_closes_the_loop_through_the_server(tmp_path):
    policy = GoToPolicy()
    with ServerThread(policy, ServerConfig(port=0)) as server:
        out = tmp_path / "episode.json"
        args = parse(server.url, "--max-steps", "24", "--steps-per-chunk", "4", "--refresh-every", "8",
                     "--json", str(out), "--video", str(tmp_path / "episode.mp4"))
        assert rollout.main(args) == 0
    summary = json.loads(out.read_text())
    assert summary["steps"] == 24 and summary["inference_calls"] == 6 and summary["fresh_reasonings"] == 3
    assert (tmp_path / "episode.mp4").stat().st_size > 0
    final_state = policy.calls[-1]["state"]  # the state the robot reported on the last request
    first_state = policy.calls[0]["state"]
    assert np.linalg.norm(final_state[:3] - TARGET) < 0.5 * np.linalg.norm(first_state[:3] - TARGET)
    assert np.linalg.norm(final_state[:3] - TARGET) < 0.03


def test_rollout_executes_the_steps_per_chunk_the_server_recommends(tmp_path):
    """Without --steps-per-chunk the rollout executes what the server's metadata says (the
    checkpoint's, serve.server.checkpoint_metadata); a server that says nothing: the whole chunk."""
    runs = {}
    for name, metadata, extra in (("recommended", {"steps_per_chunk": 2}, ()),
                                  ("told", {"steps_per_chunk": 2}, ("--steps-per-chunk", "4")),
                                  ("silent", None, ())):
        with ServerThread(GoToPolicy(), ServerConfig(port=0), metadata) as server:
            out = tmp_path / f"{name}.json"
            assert rollout.main(parse(server.url, "--max-steps", "8", "--json", str(out), *extra)) == 0
        runs[name] = json.loads(out.read_text())
    got = {name: (r["steps_per_chunk"], r["steps_per_chunk_from"], r["inference_calls"]) for name, r in runs.items()}
    assert got == {"recommended": (2, "server", 4), "told": (4, "given", 2), "silent": (None, "default", 1)}


def test_rollout_reports_a_refused_connection(capsys):
    with ServerThread(ScriptedPolicy(), ServerConfig(port=0, api_key="k")) as server:
        assert rollout.main(parse(server.url, "--max-steps", "2")) == 1
    assert "refused the connection (401)" in capsys.readouterr().err


def test_rollout_without_max_steps_runs_to_the_task_time_limit():
    from intentionvla.sim.tasks import get_task

    policy = ScriptedPolicy(chunk=np.zeros((8, 7), np.float32))  # stands still: never succeeds
    with ServerThread(policy, ServerConfig(port=0)) as server, RemotePolicy(server.url) as remote:
        summary = rollout.run_episode(remote, "phone_on_charger", seed=0)
    assert not summary["success"] and summary["steps"] == get_task("phone_on_charger").time_limit
    assert summary["inference_calls"] == -(-summary["steps"] // 8)
    seeds = [c["seed"] for c in policy.calls]  # each request names its noise seed: (episode seed, call n)
    assert len(set(seeds)) == len(seeds)


@pytest.mark.parametrize("steps_per_chunk, refresh_every, requests, fresh", [
    (None, None, 3, 3),  # 12 steps / 4-action chunks, fresh reasoning each chunk
    (2, None, 6, 6),
    (2, 4, 6, 3),  # reuse in between: fresh at steps 0, 4, 8
    (4, 8, 3, 2),
])
def test_refresh_policy_controls_decoding(server, policy, steps_per_chunk, refresh_every, requests, fresh):
    """The chunk executor asks for fresh reasoning every `refresh_every` steps; the server
    reuses the connection's last one in between, so the policy decodes only then."""
    scheduler = ActionScheduler(steps_per_chunk, refresh_every=refresh_every)
    with RemotePolicy(server.url) as remote:
        remote.reset(0)
        for t in range(12):
            if scheduler.needs_query(t):
                scheduler.add_reply(t, remote.infer({**observation(), **scheduler.request(t)}))
            assert scheduler.action(t).shape == (7,)
    assert len(policy.calls) == requests and scheduler.fresh_reasonings == fresh
    assert sum(c["reasoning"] is None for c in policy.calls) == fresh  # the policy decoded only then
    with pytest.raises(ValueError, match="refresh_every"):
        ActionScheduler(refresh_every=0)


def test_cli_parses_serve_and_rollout_arguments(monkeypatch):
    monkeypatch.delenv(cli.API_KEY_ENV, raising=False)
    args = parse_config(cli.ServeConfig, ["--policy", "ckpt", "--api-key", "k", "--workspace", "0,-1,0,1,1,1"],
                        "intentionvla serve")
    assert args.host == "127.0.0.1" and args.port == 8000 and args.key() == "k"
    limits = args.safety_limits()
    assert limits.workspace_low == (0, -1, 0) and limits.workspace_high == (1, 1, 1)
    with pytest.raises(ValueError, match="--workspace: expected 6 comma-separated numbers"):
        cli.run_serve(parse_config(cli.ServeConfig, ["--policy", "c", "--workspace", "0,1"], "intentionvla serve"))
    with pytest.raises(FileNotFoundError, match="checkpoint directory not found"):
        cli.run_serve(parse_config(cli.ServeConfig, ["--policy", "/nonexistent/ckpt"], "intentionvla serve"))
    assert parse_config(cli.ServeConfig, ["--policy", "c"], "intentionvla serve").key() is None
    monkeypatch.setenv(cli.API_KEY_ENV, "from-env")  # the key's default, read when the command runs
    assert parse_config(cli.ServeConfig, ["--policy", "c"], "intentionvla serve").key() == "from-env"
    r = parse_config(rollout.RolloutConfig, ["--server", "ws://127.0.0.1:1", "--task", "t", "--refresh-every", "8"],
                     "intentionvla sim rollout")
    assert r.refresh_every == 8 and r.steps_per_chunk is None and r.seed == 0


def test_client_reports_unreachable_server():
    with pytest.raises(ConnectionError, match="cannot reach"):
        PolicyClient("ws://127.0.0.1:9", timeout_s=2)
    with pytest.raises(ValueError, match="ws://"):
        PolicyClient("http://127.0.0.1:9")
