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
