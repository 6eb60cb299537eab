"""Robustness of the server (issue 12): the safety gate cannot be configured to send NaN
(item 4), no exception leaves a request unanswered (item 2), idle connections do not
hold slots forever (item 6), openpi's `prompt` key is the instruction (item 8)."""
import math
import time

import numpy as np
import pytest
import websockets
from openpi_client.websocket_client_policy import WebsocketClientPolicy
from websockets.sync.client import connect

from serve_helpers import ScriptedPolicy, observation
from intentionvla.cli import main
from intentionvla.client import PolicyClient, ServerError
from intentionvla.serve.safety import SafetyLimits, make_safe
from intentionvla.serve.server import ServerConfig, ServerThread

pytestmark = pytest.mark.filterwarnings("ignore:connect\\(\\) must be used:DeprecationWarning")


@pytest.mark.parametrize("limits", [dict(max_delta_pos=math.nan), dict(max_delta_rot=math.inf),
                                    dict(max_delta_pos=-0.01), dict(workspace_low=(math.nan, 0, 0)),
                                    dict(gripper_low=1.0, gripper_high=0.0)])
def test_safety_limits_must_be_finite_and_positive(limits):
    with pytest.raises(ValueError, match="finite|below|increasing"):
        SafetyLimits(**limits)


def test_serve_refuses_a_nan_limit_in_one_line(tmp_path, capsys):
    for flag, value, words in (("--max-delta-pos", "nan", "max_delta_pos must be a finite positive"),
                               ("--max-delta-rot", "inf", "max_delta_rot must be a finite positive"),
                               ("--idle-timeout", "-1", "idle timeout must be a positive")):
        rc = main(["serve", "--policy", str(tmp_path), flag, value])  # fails before loading the policy
        err = capsys.readouterr().err
        assert rc == 2 and err.startswith("error: ") and words in err and err.count("\n") == 1, err


def test_the_gate_never_emits_nan():
    actions = np.full((4, 7), 0.5, np.float32)
    safe, _ = make_safe(actions, np.array([0.3, 0, 0.2, 0, 0, 0, 1], np.float32), SafetyLimits())
    assert np.isfinite(safe).all() and np.abs(safe[:, :3]).max() <= 0.03


class StopIterationPolicy(ScriptedPolicy):
    """What transformers' rope-index code raised on a stray <|image_pad|> in the text."""

    def infer(self, observation):
        if observation.get("reasoning") is not None:
            raise StopIteration
        return super().infer(observation)


def test_stop_iteration_in_the_policy_is_answered_and_the_connection_survives():
    with ServerThread(StopIterationPolicy(), ServerConfig(port=0)) as server:
        client = PolicyClient(server.url, timeout_s=10)
        with pytest.raises(ServerError, match="policy failed"):
            client.infer(observation(reasoning="move up to the cup"))
        assert client.infer(observation())["actions"].shape == (4, 7)


def test_idle_connections_are_closed_and_free_their_slots():
    with ServerThread(ScriptedPolicy(), ServerConfig(port=0, max_connections=2, idle_timeout_s=0.3)) as server:
        idle = [connect(server.url, compression=None, max_size=None) for _ in range(2)]
        with pytest.raises(ConnectionError, match="503"):
            PolicyClient(server.url)
        for ws in idle:
            ws.recv(timeout=5)  # metadata
            with pytest.raises(websockets.ConnectionClosed) as closed:
                ws.recv(timeout=5)
            assert closed.value.rcvd.code == 1000 and "idle" in closed.value.rcvd.reason
        for _ in range(50):  # the slots free once the server has finished the connections
            try:
                with PolicyClient(server.url) as client:
                    assert client.metadata["idle_timeout_s"] == 0.3
                    for _ in range(3):  # an active client is not idle
                        time.sleep(0.2)
                        assert client.infer(observation())["actions"].shape == (4, 7)
                break
            except ConnectionError:
                time.sleep(0.05)
        else:
            pytest.fail("idle connections kept their slots")


def test_openpi_prompt_key_is_the_instruction(server, policy):
    client = WebsocketClientPolicy(server.url)
    assert client.get_server_metadata()["field_aliases"] == {"prompt": "instruction"}
    obs = observation()
    obs["prompt"] = obs.pop("instruction")
    assert client.infer(obs)["actions"].shape == (4, 7)
    assert policy.calls[-1]["instruction"] == "the cup"
    with PolicyClient(server.url) as ours:
        with pytest.raises(ServerError, match="either 'instruction' or 'prompt'"):
            ours.infer(observation(prompt="the cup"))
