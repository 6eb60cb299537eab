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
