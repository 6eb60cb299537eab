"""One policy interface for eval and serve: a checkpoint evaluated in process and the same
checkpoint served over the websocket run the same episodes, seed for seed."""
import numpy as np
import pytest

from intentionvla.eval.runner import evaluate
from intentionvla.infer.policy import CheckpointPolicy
from intentionvla.model.checkpoint import save_policy
from intentionvla.model.normalization import FeatureStats, Normalizer
from intentionvla.model.presets import build_tiny_policy
from intentionvla.serve.safety import SafetyLimits
from intentionvla.serve.server import ServerConfig, ServerThread


@pytest.fixture(scope="module")
def sampled_relative_checkpoint(tmp_path_factory):
    """A tiny relative-action policy that samples its DDIM noise (so the seeds matter)."""
    stats = FeatureStats(min=np.full(7, -0.02), max=np.full(7, 0.02), mean=np.zeros(7), std=np.ones(7))
    policy = build_tiny_policy("intentionvla", ["move left to phone", "stay at hand"], vocab_size=300, chunk_size=8,
                               action_space="relative", ddim_init_noise=1.0, max_reasoning_tokens=4)
    path = tmp_path_factory.mktemp("ckpt") / "rel"
    return save_policy(policy, path, Normalizer({"action": stats, "state": stats}),
                       {"reasoning_objects": ["phone", "hand"]})


def test_one_seed_through_eval_and_through_the_server_runs_the_same_episode(sampled_relative_checkpoint):
    settings = dict(suites="id-direct", trials=1, seed=3, max_steps=10, steps_per_chunk=4, progress=False)
    local = evaluate(str(sampled_relative_checkpoint), **settings)
    # the gate wide open: what is compared is the policy path, not the clamp
    wide = SafetyLimits(max_delta_pos=1.0, max_delta_rot=3.0, workspace_low=(-5.0, -5.0, -5.0),
                        workspace_high=(5.0, 5.0, 5.0))
    served = CheckpointPolicy.from_checkpoint(sampled_relative_checkpoint)
    with ServerThread(served, ServerConfig(port=0, safety=wide)) as server:
        remote = evaluate(server.url, **settings)
    assert remote["config"]["policy"].startswith("ws://") and remote["config"]["policy_type"] == "intentionvla"
    for a, b in zip(local["trials"], remote["trials"], strict=True):
        assert (a["task"], a["seed"], a["steps"], a["inference_calls"]) == (b["task"], b["seed"], b["steps"],
                                                                            b["inference_calls"])
        assert a["reasoning"] == b["reasoning"]  # the same vocabulary and prompt decode the same text
        np.testing.assert_allclose(a["final_state"], b["final_state"], atol=1e-5)
    moved = [np.linalg.norm(np.subtract(t["final_state"][:3], local["trials"][0]["final_state"][:3]))
             for t in local["trials"][1:]]
    assert max(moved) > 1e-3  # the episodes differ from each other: the comparison is not vacuous


def test_a_missing_server_is_named(tmp_path):
    with pytest.raises(ConnectionError, match="cannot reach a policy server"):
        evaluate("ws://127.0.0.1:9", "id-direct", trials=1, max_steps=1, progress=False)


def test_a_remote_eval_executes_the_steps_per_chunk_the_server_recommends(executing_checkpoint):
    """The server's metadata carries the checkpoint's steps per chunk; eval through it
    executes that many unless told otherwise, as eval of the checkpoint in process does."""
    from intentionvla.client import PolicyClient
    from intentionvla.serve.server import checkpoint_metadata

    settings = dict(suites="hri-static", trials=1, max_steps=6, progress=False)
    local = evaluate(str(executing_checkpoint), **settings)
    served = CheckpointPolicy.from_checkpoint(executing_checkpoint)
    with ServerThread(served, ServerConfig(port=0), checkpoint_metadata(executing_checkpoint)) as server:
        with PolicyClient(server.url) as client:
            assert client.metadata["policy"]["steps_per_chunk"] == 2
        remote = evaluate(server.url, **settings)
        told = evaluate(server.url, steps_per_chunk=3, **settings)
    assert (local["config"]["steps_per_chunk"], local["config"]["steps_per_chunk_from"]) == (2, "checkpoint")
    assert (remote["config"]["steps_per_chunk"], remote["config"]["steps_per_chunk_from"]) == (2, "server")
    assert local["trials"][0]["inference_calls"] == remote["trials"][0]["inference_calls"] == 3  # steps 0, 2, 4
    assert (told["config"]["steps_per_chunk_from"], told["trials"][0]["inference_calls"]) == ("given", 2)


def test_serve_puts_the_checkpoints_steps_per_chunk_in_its_metadata(executing_checkpoint, tiny_checkpoint,
                                                                     monkeypatch):
    from intentionvla.core.run_config import parse
    from intentionvla.serve import cli
    from intentionvla.serve.server import PolicyServer

    metadata = []

    class Started(PolicyServer):  # records the metadata `intentionvla serve` would send, serves nothing
        async def run(self):
            metadata.append(self.metadata)

    monkeypatch.setattr(cli, "PolicyServer", Started)
    for checkpoint in (executing_checkpoint, tiny_checkpoint):
        assert cli.run_serve(parse(cli.ServeConfig, ["--policy", str(checkpoint), "--port", "0"], "serve")) == 0
    assert [m["policy"]["steps_per_chunk"] for m in metadata] == [2, None]  # None: the whole chunk
