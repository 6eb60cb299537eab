import json

import pytest
import torch
from safetensors.torch import load_file, save_file

from intentionvla.model import build_tiny_policy, default_action_stats, load_policy, save_policy, save_tiny_checkpoint

from tiny_fixtures import TEXTS


@pytest.fixture(scope="module")
def saved(tmp_path_factory):
    policy = build_tiny_policy("ecot", TEXTS, vocab_size=512, seed=3, use_state=True).eval()
    path = save_policy(policy, tmp_path_factory.mktemp("ck") / "policy", default_action_stats(), {"steps": 7})
    return policy, path


def _copy(saved_path, tmp_path):
    import shutil

    dst = tmp_path / "copy"
    shutil.copytree(saved_path, dst)
    return dst


def test_round_trip_is_exact(saved, image):
    policy, path = saved
    loaded = load_policy(path)
    assert loaded.extra == {"steps": 7} and loaded.policy.config == policy.config
    a, b = policy.state_dict(), loaded.policy.state_dict()
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
    batch = policy.build_action_batch([image], ["give me the phone"], ["move left to phone"])
    batch2 = loaded.policy.build_action_batch([image], ["give me the phone"], ["move left to phone"])
    assert torch.equal(batch["input_ids"], batch2["input_ids"])  # same tokenizer + processor
    fa, fb = policy.query_features(batch), loaded.policy.query_features(batch2)
    assert torch.equal(fa, fb)
    state = torch.zeros(1, 7)
    sa = policy.sample_actions(fa, 3, state, torch.Generator().manual_seed(0))
    sb = loaded.policy.sample_actions(fb, 3, state, torch.Generator().manual_seed(0))
    assert torch.equal(sa, sb)
    assert loaded.normalizer.to_dict() == default_action_stats().to_dict()


def test_layout_has_no_pickles(saved):
    _, path = saved
    names = {p.relative_to(path).as_posix() for p in path.rglob("*") if p.is_file()}
    assert {"config.json", "model.safetensors", "normalization.json", "tokenizer.json",
            "backbone/config.json", "backbone/model.safetensors"} <= names
    assert not [n for n in names if n.endswith((".bin", ".pt", ".pth", ".pkl"))]
    assert json.loads((path / "config.json").read_text())["policy_type"] == "ecot"


def test_bf16_load(saved):
    loaded = load_policy(saved[1], dtype=torch.bfloat16)
    assert loaded.policy.backbone.dtype == torch.bfloat16 and loaded.policy.queries.dtype == torch.float32


def test_overwrite_is_atomic_and_write_extra_lands_inside(tmp_path):
    path = save_tiny_checkpoint(tmp_path / "ck", "intentionvla", TEXTS, seed=0)
    before = load_file(path / "model.safetensors")["queries"]

    def add_train_state(tmp_dir):
        (tmp_dir / "train_state").mkdir()
        (tmp_dir / "train_state" / "step.json").write_text('{"step": 5}')

    save_tiny_checkpoint(tmp_path / "ck", "intentionvla", TEXTS, seed=1)
    policy = build_tiny_policy("intentionvla", TEXTS, seed=2)
    save_policy(policy, path, default_action_stats(), write_extra=add_train_state)
    assert not torch.equal(load_file(path / "model.safetensors")["queries"], before)
    assert (path / "train_state" / "step.json").is_file()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ck"]  # no tmp / old dirs left


def test_failed_save_leaves_the_previous_checkpoint(tmp_path):
    path = save_tiny_checkpoint(tmp_path / "ck", "intentionvla", TEXTS)
    before = (path / "model.safetensors").read_bytes()

    def crash(_):
        raise RuntimeError("disk full")

    with pytest.raises(RuntimeError, match="disk full"):
        save_policy(build_tiny_policy("intentionvla", TEXTS, seed=5), path, default_action_stats(), write_extra=crash)
    assert (path / "model.safetensors").read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ck"]


def test_missing_and_broken_checkpoints_raise_clearly(saved, tmp_path):
    with pytest.raises(FileNotFoundError, match="not found"):
        load_policy(tmp_path / "nowhere")
    ck = _copy(saved[1], tmp_path)
    (ck / "normalization.json").unlink()
    with pytest.raises(FileNotFoundError, match="normalization.json"):
        load_policy(ck)


def test_truncated_backbone_weights_are_a_clear_error(saved, tmp_path):
    ck = _copy(saved[1], tmp_path)
    weights = ck / "backbone" / "model.safetensors"
    weights.write_bytes(weights.read_bytes()[: weights.stat().st_size // 2])
    with pytest.raises(ValueError, match="cannot load backbone weights"):
        load_policy(ck)


def test_wrong_policy_type_raises(saved, tmp_path):
    with pytest.raises(ValueError, match="expected 'intentionvla'"):
        load_policy(saved[1], expected_policy_type="intentionvla")
    ck = _copy(saved[1], tmp_path)
    cfg = json.loads((ck / "config.json").read_text())
    cfg["policy"]["policy_type"] = "openvla"
    (ck / "config.json").write_text(json.dumps(cfg))
    with pytest.raises(ValueError, match="policy_type must be one of"):
        load_policy(ck)


def test_shape_mismatch_raises(saved, tmp_path):
    ck = _copy(saved[1], tmp_path)
    cfg = json.loads((ck / "config.json").read_text())
    cfg["policy"]["num_queries"] = 4
    (ck / "config.json").write_text(json.dumps(cfg))
    with pytest.raises(ValueError, match="shape_mismatch=.*queries"):
        load_policy(ck)


def test_backbone_mismatch_and_corrupt_weights_raise(saved, tmp_path):
    ck = _copy(saved[1], tmp_path)
    weights = load_file(ck / "backbone" / "model.safetensors")
    key = next(k for k in weights if k.endswith("embed_tokens.weight"))
    weights[key] = weights[key][:, :128].contiguous()
    save_file(weights, ck / "backbone" / "model.safetensors", metadata={"format": "pt"})
    with pytest.raises(ValueError, match="backbone"):
        load_policy(ck)
    (ck / "model.safetensors").write_bytes(b"garbage")
    with pytest.raises(ValueError):
        load_policy(ck)


def test_bad_config_json_raises(saved, tmp_path):
    ck = _copy(saved[1], tmp_path)
    (ck / "config.json").write_text("{")
    with pytest.raises(ValueError, match="not valid JSON"):
        load_policy(ck)
    (ck / "config.json").write_text(json.dumps({"format_version": 99, "policy": {}}))
    with pytest.raises(ValueError, match="format_version"):
        load_policy(ck)
