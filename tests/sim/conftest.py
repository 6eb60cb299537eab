"""Shared fixtures for the simulator tests: one small-image env reused per module."""
import pytest

from intentionvla.sim.env import IntentionSimEnv


@pytest.fixture(scope="module")
def small_env():
    env = IntentionSimEnv(image_size=64, gt_boxes=True)
    yield env
    env.close()
