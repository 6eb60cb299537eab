"""The `qwen2.5-vl` preset reads any local Hugging Face directory (here: a tiny one)."""
import pytest
import torch

from intentionvla.model import BackboneConfig, PolicyConfig, build_policy, build_tiny_policy

from tiny_fixtures import TEXTS


@pytest.fixture(scope="module")
def hf_dir(tmp_path_factory):
    """A directory laid out like a downloaded Qwen2.5-VL checkpoint (weights + tokenizer)."""
    source = build_tiny_policy("intentionvla", TEXTS, vocab_size=512, seed=7)
    path = tmp_path_factory.mktemp("hf") / "Qwen2.5-VL-tiny"
    source.backbone.hf.save_pretrained(path)
    source.tokenizer.save_pretrained(path)
    return source, path


def test_local_hf_checkpoint_loads_through_the_same_adapter(hf_dir, image):
    source, path = hf_dir
    config = PolicyConfig(backbone=BackboneConfig(preset="qwen2.5-vl", path=str(path), dtype="bfloat16"))
    policy = build_policy(config)
    assert policy.backbone.dtype == torch.bfloat16
    for (name, a), (_, b) in zip(source.backbone.state_dict().items(), policy.backbone.state_dict().items()):
        assert torch.equal(a.to(torch.bfloat16), b), name
    batch = policy.build_action_batch([image], ["give me the phone"], ["move left to phone"])
    assert policy.query_features(batch).shape == (1, 8, source.backbone.hidden_size)


def test_missing_local_checkpoint_is_a_clear_error(tmp_path):
    config = PolicyConfig(backbone=BackboneConfig(preset="qwen2.5-vl", path=str(tmp_path / "nope")))
    with pytest.raises(FileNotFoundError, match="not a directory"):
        build_policy(config)
    with pytest.raises(ValueError, match="tokenizer"):
        build_policy(PolicyConfig())  # tiny needs a tokenizer
