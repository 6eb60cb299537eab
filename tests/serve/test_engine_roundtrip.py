"""The real tiny InferenceEngine behind the server, driven by the real openpi-client."""
import numpy as np
import pytest
from openpi_client.websocket_client_policy import WebsocketClientPolicy

from intentionvla.infer.policy import CheckpointPolicy
from intentionvla.client import PolicyClient, ServerError
from intentionvla.serve.server import ServerConfig, ServerThread

pytestmark = pytest.mark.filterwarnings("ignore:connect\\(\\) must be used:DeprecationWarning")


@pytest.fixture(scope="module")
def checkpoint_policy(tmp_path_factory):
    from intentionvla.infer.engine import InferenceEngine
    from intentionvla.model.checkpoint import save_policy
    from intentionvla.model.normalization import FeatureStats, Normalizer
    from intentionvla.model.presets import build_tiny_policy

    stats = FeatureStats(min=np.full(7, -0.1), max=np.full(7, 0.1), mean=np.zeros(7), std=np.ones(7))
    path = save_policy(build_tiny_policy("intentionvla", chunk_size=4, max_reasoning_tokens=4),
                       tmp_path_factory.mktemp("ckpt") / "tiny", Normalizer({"action": stats, "state": stats}))
    return CheckpointPolicy(InferenceEngine.from_checkpoint(path))


def obs(**extra):
    rng = np.random.default_rng(0)
    out = {"image": rng.integers(0, 256, (224, 224, 3), dtype=np.uint8), "instruction": "I am thirsty",
           "state": np.array([0.3, 0.0, 0.2, 0, 0, 0, 1], np.float32)}
    out.update(extra)
    return out


def test_tiny_engine_round_trip_with_openpi_client(checkpoint_policy):
    with ServerThread(checkpoint_policy, ServerConfig(port=0)) as server:
        client = WebsocketClientPolicy(server.url)
        meta = client.get_server_metadata()
        assert meta["policy"]["policy_type"] == "intentionvla" and meta["observation_schema"]["state"]["required"]
        reply = client.infer(obs())
        actions = reply["actions"]
        assert actions.shape == (4, 7) and np.isfinite(actions).all()
        assert np.abs(actions[:, :3]).max() <= 0.03 + 1e-6 and (0 <= actions[:, 6]).all() and (actions[:, 6] <= 1).all()
        assert isinstance(reply["reasoning"], str)
        assert set(reply["timing"]) >= {"vision_prefill_s", "decode_s", "query_s", "denoise_s", "total_s"}
        reused = client.infer(obs(reuse_reasoning=True))
        assert reused["reasoning"] == reply["reasoning"] and reused["reasoning_reused"]
        assert reused["timing"]["decode_s"] == 0.0 or reused["timing"]["decode_s"] < reply["timing"]["decode_s"]


def test_engine_errors_reach_the_client_clearly(checkpoint_policy):
    with ServerThread(checkpoint_policy, ServerConfig(port=0)) as server, PolicyClient(server.url) as client:
        with pytest.raises(ServerError, match="policy rejected the observation: instruction must be a non-empty"):
            client.infer(obs(instruction="   "))
        with pytest.raises(ServerError, match="'image' has shape"):
            client.infer(obs(image=np.zeros((224, 224), np.uint8)))
        with pytest.raises(ServerError, match="missing required observation key 'state'"):
            client.infer({k: v for k, v in obs().items() if k != "state"})
        assert client.infer(obs())["actions"].shape == (4, 7)


def test_relative_policy_replies_with_deltas_that_reach_its_targets(tmp_path):
    """A relative action-space policy predicts world-frame targets; the wire format stays
    per-step deltas, the ones that reach those targets from the state sent."""
    from intentionvla.infer.engine import InferenceEngine
    from intentionvla.model.checkpoint import save_policy
    from intentionvla.model.normalization import FeatureStats, Normalizer
    from intentionvla.model.presets import build_tiny_policy

    stats = FeatureStats(min=np.full(7, -0.02), max=np.full(7, 0.02), mean=np.zeros(7), std=np.ones(7))
    policy = build_tiny_policy("action-only", chunk_size=4, action_space="relative", ddim_init_noise=0.0)
    engine = InferenceEngine.from_checkpoint(save_policy(policy, tmp_path / "rel", Normalizer({"action": stats,
                                                                                               "state": stats})))
    sent = obs()
    direct = engine.infer(sent["image"], sent["instruction"], sent["state"])
    assert direct.chunk.targets is not None
    with ServerThread(CheckpointPolicy(engine), ServerConfig(port=0)) as server, PolicyClient(server.url) as client:
        assert client.metadata["observation_schema"]["state"]["required"]  # the policy needs it
        with pytest.raises(ServerError, match="missing required observation key 'state'"):
            client.infer({k: v for k, v in sent.items() if k != "state"})
        reply = client.infer(sent)  # deterministic sampling (ddim_init_noise 0): the same chunk
    reached = sent["state"][:3] + np.cumsum(reply["actions"][:, :3], axis=0)
    np.testing.assert_allclose(reached, direct.chunk.targets, atol=1e-5)
    np.testing.assert_allclose(reply["targets"], direct.chunk.targets, atol=1e-6)  # for clients that track them
