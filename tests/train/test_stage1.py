"""Stage 1 overfits a small batch and then decodes the right compact reasoning greedily."""
from __future__ import annotations

import json

from train_synthetic import compact_text

from intentionvla.infer.engine import InferenceEngine
from intentionvla.train.loop import read_log


def test_stage1_loss_falls_by_a_large_factor(stage1_run):
    out, result = stage1_run
    assert result.step == 150
    assert result.losses[-1] < result.losses[0] / 20, (result.losses[0], result.losses[-1])
    log = read_log(out)
    assert [r["step"] for r in log] == list(range(10, 151, 10))
    assert all(r["loss"] > 0 and r["lr"] >= 0 for r in log)


def test_stage1_checkpoint_generates_compact_reasoning(stage1_run, frames):
    out, _ = stage1_run
    engine = InferenceEngine.from_checkpoint(out)
    assert engine.config.prompt_template == "{instruction}\nnext move:"
    correct = 0
    for e in frames.episodes():
        for i in range(frames.num_frames(e)):
            result = engine.infer(frames.image(e, i), frames.instruction(e))
            correct += result.reasoning.strip() == compact_text(e, i)
            assert result.actions.shape == (engine.config.chunk_size, 7)
    assert correct == 8, f"{correct}/8 frames decoded their compact reasoning"
    config = json.loads((out / "config.json").read_text())
    assert config["extra"]["stage"] == 1


def test_an_ecot_checkpoint_records_the_tokens_of_its_chains(frames, tmp_path):
    """A policy that reasons without a grammar (ECoT) saves the token ids of its training
    chains; the engine then decodes among them, and a policy with a grammar saves none."""
    from train_synthetic import Sample, stage1_config

    from intentionvla.train.data import Stage1Dataset
    from intentionvla.train.stage1 import run_stage1

    chains = {e: f"the user wants the cup {e}. gripper at ({e}, 4). move left to cup" for e in frames.episodes()}
    samples = [Sample(e, i, "ecot", frames.instruction(e), chains[e])
               for e in frames.episodes() for i in range(frames.num_frames(e))]
    out = tmp_path / "ecot"
    run_stage1(stage1_config(out, steps=2, policy_type="ecot"), dataset=Stage1Dataset(samples, frames))
    saved = json.loads((out / "config.json").read_text())["extra"]["reasoning_vocabulary"]
    engine = InferenceEngine.from_checkpoint(out)
    tokenize = engine.policy.tokenizer
    tokens = {i for text in chains.values() for i in tokenize(text, add_special_tokens=False)["input_ids"]}
    assert set(saved) == tokens and saved == sorted(saved)
    assert set(engine.vocabulary.tolist()) == tokens | engine.stop_ids
    assert set(engine.infer(frames.image(0, 0), frames.instruction(0)).reasoning_ids) <= tokens


def test_frozen_embeddings_and_format_batches_train_the_rest_and_resume(frames, tmp_path):
    """--freeze-embeddings keeps the token embeddings (the tied head too) at their initial
    values while the decoder trains; --group-formats batches resume to the same weights."""
    import torch
    from train_synthetic import make_stage1_samples, stage1_config

    from intentionvla.model import load_policy
    from intentionvla.train.data import Stage1Dataset
    from intentionvla.train.stage1 import build_initial_policy, run_stage1

    dataset = Stage1Dataset(make_stage1_samples(frames), frames)
    flags = dict(steps=4, freeze_embeddings=True, group_formats=True, save_every=2)
    cfg = stage1_config(tmp_path / "whole", **flags)
    run_stage1(cfg, dataset=dataset)
    start = build_initial_policy(cfg, dataset.texts()).backbone
    trained = load_policy(tmp_path / "whole").policy.backbone
    assert torch.equal(trained.token_embeddings.weight, start.token_embeddings.weight)
    changed = [n for (n, a), b in zip(trained.named_parameters(), start.parameters()) if not torch.equal(a, b)]
    assert changed and not any("embed_tokens" in n for n in changed)
    assert json.loads((tmp_path / "whole" / "config.json").read_text())["extra"]["train"]["group_formats"]

    run_stage1(stage1_config(tmp_path / "split", **flags, stop_after=2), dataset=dataset)
    run_stage1(stage1_config(tmp_path / "split", **flags, resume=True), dataset=dataset)
    resumed = load_policy(tmp_path / "split").policy.backbone
    for (name, a), b in zip(trained.named_parameters(), resumed.parameters()):
        torch.testing.assert_close(a, b, msg=name)
