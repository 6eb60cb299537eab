"""Suite-wide settings: one torch thread (steady timings on a shared 2-core machine),
offscreen EGL rendering, and no model-hub access."""
import os
import sys
from pathlib import Path

import numpy as np
import pytest

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", os.environ["MUJOCO_GL"])
os.environ["HF_HUB_OFFLINE"] = "1"
os.environ["TRANSFORMERS_OFFLINE"] = "1"
os.environ.setdefault("TOKENIZERS_PARALLELISM", "false")

try:
    import torch

    torch.set_num_threads(1)
except ImportError:  # pragma: no cover - torch is a hard dependency
    pass

sys.path.insert(0, str(Path(__file__).parent))  # tiny_fixtures (pytest runs in importlib mode)


@pytest.fixture(scope="module")
def image() -> np.ndarray:
    """A random 224x224 RGB test image."""
    return np.random.default_rng(0).integers(0, 256, (224, 224, 3), dtype=np.uint8)


@pytest.fixture(autouse=True)
def _sigint_handler_is_left_alone():
    """A test that leaves Ctrl-C ignored (or handled elsewhere) breaks every later test that
    interrupts the process; name it where it happens instead."""
    import signal

    before = signal.getsignal(signal.SIGINT)
    yield
    after = signal.getsignal(signal.SIGINT)
    assert after is before, f"this test changed the SIGINT handler from {before!r} to {after!r}"
