"""Shared fixtures: synthetic frames and one trained stage-1 checkpoint per session."""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))

from train_synthetic import TINY_OVERRIDES, compact_reasoning, stage1_config, make_frames, make_stage1_samples  # noqa: E402

from intentionvla.train.data import Stage1Dataset, Stage2Dataset  # noqa: E402
from intentionvla.train.normalization import normalizer_from_arrays  # noqa: E402


@pytest.fixture(scope="session")
def frames():
    return make_frames(episodes=2, length=4)


@pytest.fixture(scope="session")
def compact_dataset(frames):
    return Stage1Dataset(make_stage1_samples(frames, ("compact",)), frames)


@pytest.fixture(scope="session")
def stage1_run(tmp_path_factory, compact_dataset):
    """Stage 1 overfit on the compact format: (checkpoint dir, LoopResult)."""
    from intentionvla.train.stage1 import run_stage1

    out = tmp_path_factory.mktemp("stage1") / "ckpt"
    result = run_stage1(stage1_config(out), dataset=compact_dataset)
    return out, result


@pytest.fixture(scope="session")
def stage2_dataset(frames):
    actions = np.concatenate([frames.actions(e) for e in frames.episodes()])
    return Stage2Dataset(frames, compact_reasoning(frames), horizon=TINY_OVERRIDES["chunk_size"],
                         normalizer=normalizer_from_arrays(actions))
