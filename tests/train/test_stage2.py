"""Stage 2 overfits: after training on cached features, DDIM samples approach the
training action chunks; the uncached modes train the parts they promise."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from intentionvla.model import load_policy
from intentionvla.train.feature_cache import CACHE_DIR
from intentionvla.train.stage2 import Stage2Config, run_stage2


def _config(init, out, **kw):
    base = dict(init=str(init), out=str(out), steps=400, batch_size=8, lr=3e-3, warmup_steps=10,
                progress=False, log_every=50, n_noise_samples=8)
    base.update(kw)
    return Stage2Config(**base)


def test_stage2_cached_overfits(stage1_run, stage2_dataset, tmp_path):
    init, _ = stage1_run
    out = tmp_path / "s2"
    result = run_stage2(_config(init, out), dataset=stage2_dataset)
    assert np.mean(result.losses[-20:]) < result.losses[0] / 5
    assert (out / CACHE_DIR / "cache.json").is_file()

    loaded = load_policy(out)
    policy = loaded.policy
    targets = torch.from_numpy(np.stack([stage2_dataset.chunk(i) for i in range(len(stage2_dataset))]))
    examples = [stage2_dataset[i] for i in range(len(stage2_dataset))]
    batch = policy.build_action_batch([x.image for x in examples], [x.instruction for x in examples],
                                      [x.reasoning for x in examples])
    feats = policy.query_features(batch)
    samples = policy.sample_actions(feats, generator=torch.Generator().manual_seed(0))
    err = (samples - targets).abs().mean().item()
    baseline = (targets - targets.mean(0, keepdim=True)).abs().mean().item()  # predict the mean chunk
    assert err < 0.5 * baseline, (err, baseline)

    # VLM and queries untouched in the default mode.
    init_policy = load_policy(init).policy
    assert torch.equal(init_policy.queries, policy.queries)
    for (n, a), (_, b) in zip(init_policy.backbone.state_dict().items(), policy.backbone.state_dict().items()):
        assert torch.equal(a, b), n


@pytest.mark.parametrize("mode", ["train_queries", "train_vlm"])
def test_stage2_uncached_modes_train_what_they_say(stage1_run, stage2_dataset, tmp_path, mode):
    init, _ = stage1_run
    out = tmp_path / mode
    run_stage2(_config(init, out, steps=3, **{mode: True}), dataset=stage2_dataset)
    assert not (out / CACHE_DIR).exists()
    before, after = load_policy(init).policy, load_policy(out).policy
    assert not torch.equal(before.queries, after.queries)
    emb = lambda p: p.backbone.hf.model.language_model.embed_tokens.weight  # noqa: E731
    assert torch.equal(emb(before), emb(after)) == (mode == "train_queries")


def test_a_namer_needs_the_head_and_a_resume_keeps_its_frame_stride(stage1_run, stage2_dataset, tmp_path):
    """--namer on a policy without a pose head is refused by name, and resuming a run with
    another frame stride than its checkpoint's is refused too (it would change the run)."""
    init, _ = stage1_run
    with pytest.raises(ValueError, match="--namer needs the pose head; .* built without a pose head"):
        run_stage2(_config(init, tmp_path / "a", steps=2, namer="text"), dataset=stage2_dataset)
    run_stage2(_config(init, tmp_path / "b", steps=2), dataset=stage2_dataset)
    with pytest.raises(ValueError, match="frame_stride: 1 -> 2"):
        run_stage2(_config(init, tmp_path / "b", steps=2, resume=True, frame_stride=2), dataset=stage2_dataset)


def test_the_checkpoint_records_the_steps_per_chunk_it_is_meant_for(stage1_run, stage2_dataset, tmp_path):
    """Stage 2 writes how the checkpoint's chunks are meant to be executed (extra.execution,
    what eval and serve read; at most the chunk, the recipe's 8 by default); a run resumed
    from a checkpoint saved before that existed goes on and records it."""
    import json

    from intentionvla.eval.policy import checkpoint_steps_per_chunk

    init, _ = stage1_run
    with pytest.raises(ValueError, match="--steps-per-chunk must be >= 1"):
        run_stage2(_config(init, tmp_path / "none", steps=2, steps_per_chunk=0), dataset=stage2_dataset)
    run_stage2(_config(init, tmp_path / "three", steps=2, steps_per_chunk=3), dataset=stage2_dataset)
    assert checkpoint_steps_per_chunk(tmp_path / "three") == 3
    old = tmp_path / "old"
    run_stage2(_config(init, old, steps=2), dataset=stage2_dataset)
    assert checkpoint_steps_per_chunk(old) == 4  # 8 of 4-step chunks: the whole chunk
    config = json.loads((old / "config.json").read_text())
    del config["extra"]["execution"], config["extra"]["train"]["steps_per_chunk"]  # as saved before them
    (old / "config.json").write_text(json.dumps(config))
    assert checkpoint_steps_per_chunk(old) is None
    result = run_stage2(_config(init, old, steps=3, resume=True), dataset=stage2_dataset)
    assert result.step == 3 and checkpoint_steps_per_chunk(old) == 4


@pytest.fixture(scope="module")
def pi0_run(tmp_path_factory, compact_dataset, frames):
    """A tiny pi0 policy: 2 stage-1 steps, then 300 stage-2 steps of flow matching on the
    cached prefix -> (stage-1 dir, stage-2 dir, dataset, LoopResult)."""
    from intentionvla.train.data import Stage2Dataset
    from intentionvla.train.normalization import normalizer_from_arrays
    from intentionvla.train.stage1 import run_stage1
    from train_synthetic import TINY_OVERRIDES, stage1_config

    root = tmp_path_factory.mktemp("pi0")
    run_stage1(stage1_config(root / "s1", policy_type="pi0", steps=2), dataset=compact_dataset)
    actions = np.concatenate([frames.actions(e) for e in frames.episodes()])
    dataset = Stage2Dataset(frames, None, horizon=TINY_OVERRIDES["chunk_size"],
                            normalizer=normalizer_from_arrays(actions), policy_type="pi0")
    result = run_stage2(_config(root / "s1", root / "s2", steps=300, n_noise_samples=4), dataset=dataset)
    return root / "s1", root / "s2", dataset, result


def test_pi0_flow_matching_learns_the_chunks_from_the_cached_prefix(pi0_run):
    """pi0: the expert trains on the VLM's cached keys and values (bfloat16 in the cache),
    its loss falls, and 10 Euler steps from the reloaded checkpoint's fresh prefix come
    near each frame's chunk; the VLM is untouched."""
    from safetensors.torch import load_file

    init, out, dataset, result = pi0_run
    assert np.mean(result.losses[-20:]) < result.losses[0] / 3
    shard = load_file(str(next((out / CACHE_DIR).glob("shard-*.safetensors"))))
    assert shard["prefix_kv"].dtype == torch.bfloat16 and "features" not in shard

    policy = load_policy(out).policy
    assert policy.config.policy_type == "pi0" and policy.queries is None
    targets = torch.from_numpy(np.stack([dataset.chunk(i) for i in range(len(dataset))]))
    examples = [dataset[i] for i in range(len(dataset))]
    prefix, _ = policy.action_states(policy.build_action_batch([x.image for x in examples],
                                                               [x.instruction for x in examples]))
    samples = policy.sample_actions(prefix, generator=torch.Generator().manual_seed(0))
    err = (samples - targets).abs().mean().item()
    baseline = (targets - targets.mean(0, keepdim=True)).abs().mean().item()  # predict the mean chunk
    assert err < 0.5 * baseline, (err, baseline)
    before = load_policy(init).policy
    for (n, a), (_, b) in zip(before.backbone.state_dict().items(), policy.backbone.state_dict().items()):
        assert torch.equal(a, b), n


@pytest.mark.filterwarnings("ignore:connect\\(\\) must be used:DeprecationWarning")
def test_a_trained_pi0_checkpoint_serves_over_the_websocket_protocol(pi0_run):
    """The trained checkpoint behind the real server and openpi-client: the engine's
    KV-cached prefix gives the chunk the batched prefix gives, and the server sends it."""
    from openpi_client.websocket_client_policy import WebsocketClientPolicy

    from intentionvla.infer.engine import InferenceEngine
    from intentionvla.infer.policy import CheckpointPolicy
    from intentionvla.serve.server import ServerConfig, ServerThread

    _, out, dataset, _ = pi0_run
    engine = InferenceEngine.from_checkpoint(out)
    example = dataset[len(dataset) - 1]
    image = np.asarray(example.image)
    cached = engine.infer(image, example.instruction, seed=3)
    assert cached.reasoning == "" and cached.decode_steps == 0 and cached.actions.shape == (4, 7)
    policy = engine.policy
    prefix, _ = policy.action_states(policy.build_action_batch([image], [example.instruction]))
    full = policy.sample_actions(prefix, generator=torch.Generator().manual_seed(3))
    want = engine.normalizer.unnormalize("action", full[0].numpy())
    np.testing.assert_allclose(cached.actions[:, :6], want[:, :6], atol=1e-4)

    with ServerThread(CheckpointPolicy(engine), ServerConfig(port=0)) as server:
        client = WebsocketClientPolicy(server.url)
        assert client.get_server_metadata()["policy"]["policy_type"] == "pi0"
        reply = client.infer({"image": image, "instruction": example.instruction, "state": np.zeros(7, np.float32)})
        assert reply["actions"].shape == (4, 7) and np.isfinite(reply["actions"]).all()
        assert reply["reasoning"] == ""
