"""Closed loop over the network: the real simulator driven through the server."""
import argparse
import json

import numpy as np
from serve_helpers import Result, ScriptedPolicy
from intentionvla.serve import rollout
from intentionvla.serve.server import ServerConfig, ServerThread

TARGET = np.array([0.30, 0.08, 0.12])


class GoToPolicy(ScriptedPolicy):
    """Plans a chunk that walks the end effector from the observed state to TARGET."""

    def infer(self, image, instruction, state, reasoning=None):
        self.calls.append({"reasoning": reasoning, "state": state})
        pos, chunk = state[:3].astype(np.float64), np.zeros((8, 7), np.float32)
        for step in chunk:
            step[:3] = np.clip(TARGET - pos, -0.05, 0.05)  # beyond the server's 3 cm limit
            pos = pos + np.clip(step[:3], -0.03, 0.03)
            step[6] = 1.0
        return Result(chunk, reasoning or f"move to the target #{len(self.calls)}", {"decode_s": 0.0})


def parse(url, *extra):
    parser = argparse.ArgumentParser()
    rollout.add_arguments(parser)
    return parser.parse_args(["--server", url, "--task", "phone_on_moving_hand", "--seed", "1", *extra])


def test_rollout_closes_the_loop_through_the_server(tmp_path):
    policy = GoToPolicy()
    with ServerThread(policy, ServerConfig(port=0)) as server:
        out = tmp_path / "episode.json"
        args = parse(server.url, "--max-steps", "24", "--steps-per-chunk", "4", "--refresh-every", "8",
                     "--json", str(out), "--video", str(tmp_path / "episode.mp4"))
        assert rollout.main(args) == 0
    summary = json.loads(out.read_text())
    assert summary["steps"] == 24 and summary["requests"] == 6 and summary["fresh_reasonings"] == 3
    assert (tmp_path / "episode.mp4").stat().st_size > 0
    final_state = policy.calls[-1]["state"]  # the state the robot reported on the last request
    first_state = policy.calls[0]["state"]
    assert np.linalg.norm(final_state[:3] - TARGET) < 0.5 * np.linalg.norm(first_state[:3] - TARGET)
    assert np.linalg.norm(final_state[:3] - TARGET) < 0.03


def test_rollout_reports_a_refused_connection(capsys):
    with ServerThread(ScriptedPolicy(), ServerConfig(port=0, api_key="k")) as server:
        assert rollout.main(parse(server.url, "--max-steps", "2")) == 1
    assert "refused the connection (401)" in capsys.readouterr().err


def test_rollout_without_max_steps_runs_to_the_task_time_limit():
    from intentionvla.sim.tasks import get_task

    policy = ScriptedPolicy(chunk=np.zeros((8, 7), np.float32))  # stands still: never succeeds
    with ServerThread(policy, ServerConfig(port=0)) as server:
        from intentionvla.serve.client import PolicyClient

        with PolicyClient(server.url) as client:
            summary, _ = rollout.run_episode(client, "phone_on_charger", seed=0)
    assert not summary["success"] and summary["steps"] == get_task("phone_on_charger").time_limit
    assert summary["requests"] == -(-summary["steps"] // 8)
