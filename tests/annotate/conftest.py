"""Fixtures for the annotation tests: a small simulator recording (session-scoped)."""
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))  # fake_openai, annotate_synthetic, tiny_florence


@pytest.fixture(scope="session")
def recorded(tmp_path_factory) -> Path:
    """2 expert episodes of phone_on_hand at 96 px, recorded by the real simulator."""
    record = pytest.importorskip("intentionvla.sim.record", reason="simulator recorder not available")
    root = tmp_path_factory.mktemp("recorded") / "ds"
    record.record_dataset("train", 2, root, seed=0, workers=1, tasks=["phone_on_hand"], image_size=96)
    return root
