"""Random-init tiny checkpoints for harness tests (built once per session, seconds)."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

def _save_tiny(out: Path, extra: dict | None = None) -> Path:
    from intentionvla.model.checkpoint import save_policy
    from intentionvla.model.normalization import FeatureStats, Normalizer
    from intentionvla.model.presets import build_tiny_policy

    policy = build_tiny_policy("intentionvla", chunk_size=4, num_inference_steps=2, max_reasoning_tokens=4)
    rng = np.random.default_rng(0)
    actions = np.concatenate([rng.uniform(-0.01, 0.01, (64, 6)), rng.uniform(0, 1, (64, 1))], axis=1)  # (64, 7)
    normalizer = Normalizer({"action": FeatureStats.from_data(actions)})
    return save_policy(policy, out, normalizer, extra)


@pytest.fixture(scope="session")
def tiny_checkpoint(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Saved without a recommended execution, as checkpoints before it were: the whole chunk."""
    return _save_tiny(tmp_path_factory.mktemp("tiny") / "policy")


@pytest.fixture(scope="session")
def executing_checkpoint(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The same policy, recommending 2 actions of each 4-step chunk (as stage 2 records it)."""
    from intentionvla.core.execution import execution_extra

    return _save_tiny(tmp_path_factory.mktemp("tiny") / "executing", execution_extra(2))
