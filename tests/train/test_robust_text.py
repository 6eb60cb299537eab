"""Robustness (issue 12, items 2/3): a special token in the training text fails before
the first step with a message naming it (it used to die mid-run with a shape mismatch)."""
from __future__ import annotations

import dataclasses

import pytest
from train_synthetic import make_stage1_samples, stage1_config

from intentionvla.train.data import Stage1Dataset
from intentionvla.train.stage1 import run_stage1


def test_a_special_token_in_a_target_is_refused_before_training(frames, tmp_path):
    samples = make_stage1_samples(frames, ("compact",))
    samples[3] = dataclasses.replace(samples[3], target="move up to <|image_pad|>")
    with pytest.raises(ValueError, match=r"'move up to <\|image_pad\|>' contains the special token"):
        run_stage1(stage1_config(tmp_path / "out", steps=1), dataset=Stage1Dataset(samples, frames))
    assert not (tmp_path / "out").exists()
