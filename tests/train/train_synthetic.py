"""Synthetic stage-1 / stage-2 data and tiny model sizes for fast training tests."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from intentionvla.train.data import InMemoryFrames

# A very small tiny preset: 56x56 images -> 2x2 = 4 vision tokens.
TINY_OVERRIDES = {
    "backbone": {
        "image_max_pixels": 56 * 56,
        "tiny": {"hidden_size": 64, "num_layers": 2},
    },
    "num_queries": 4,
    "chunk_size": 4,
    "diffusion_hidden": 64,
    "connector_layers": 1,
    "dit_layers": 2,
    "num_heads": 2,
    "num_train_timesteps": 50,
    "num_inference_steps": 10,
}

DIRECTIONS = ["left", "right", "forward", "up"]
OBJECTS = ["phone", "marker", "rag", "gluestick"]


@dataclass(frozen=True)
class Sample:
    episode_index: int
    frame_index: int
    kind: str
    prompt: str
    target: str


def make_frames(episodes: int = 2, length: int = 6, seed: int = 0, size: int = 56) -> InMemoryFrames:
    """Episodes whose image colour encodes the episode and whose actions are smooth."""
    rng = np.random.default_rng(seed)
    images, actions, states, instructions = {}, {}, {}, {}
    for e in range(episodes):
        colour = np.array([60 + 60 * e, 200 - 50 * e, 100], dtype=np.uint8)
        img = np.broadcast_to(colour, (length, size, size, 3)).copy()
        img[:, : size // 2, : size // 2] = 255 - colour  # a corner patch so patches differ
        for i in range(length):
            img[i, size // 2 :, size // 2 :] = (255 * i // max(1, length - 1), 0, 255)  # frame-coded patch
        images[e] = img
        t = np.linspace(0, 1, length)[:, None]
        act = np.concatenate([0.02 * np.sin(3 * t + e) * np.ones((1, 3)),
                              0.05 * np.cos(2 * t + e) * np.ones((1, 3)),
                              (t < 0.5).astype(float)], axis=1)
        actions[e] = act.astype(np.float32) + rng.normal(0, 1e-4, act.shape).astype(np.float32)
        states[e] = rng.normal(0, 0.1, (length, 7)).astype(np.float32)
        instructions[e] = f"bring me the {OBJECTS[e % len(OBJECTS)]}"
    return InMemoryFrames(images, actions, instructions, states)


def compact_text(e: int, i: int) -> str:
    return f"move {DIRECTIONS[(e + i) % len(DIRECTIONS)]} to {OBJECTS[e % len(OBJECTS)]}"


def make_stage1_samples(frames: InMemoryFrames, kinds=("intention", "spatial", "compact")) -> list[Sample]:
    out = []
    for e in frames.episodes():
        instr = frames.instruction(e)
        obj = OBJECTS[e % len(OBJECTS)]
        for i in range(frames.num_frames(e)):
            texts = {
                "intention": f"1. {instr}\n2. wants the {obj}\n3. {obj}\n4. hand",
                "spatial": f"gripper ({10 + i}, {20 + e}). {obj} [1, 2, 3, 4]. actions {i} {e} 8 8 8 8",
                "compact": compact_text(e, i),
            }
            suffix = {"intention": "intention:", "spatial": "spatial:", "compact": "next move:"}
            for kind in kinds:
                out.append(Sample(e, i, kind, f"{instr}\n{suffix[kind]}", texts[kind]))
    return out


def compact_reasoning(frames: InMemoryFrames) -> dict[tuple[int, int], str]:
    return {(e, i): compact_text(e, i) for e in frames.episodes() for i in range(frames.num_frames(e))}


def stage1_config(out, **kw):
    from intentionvla.train.stage1 import Stage1Config

    base = dict(out=str(out), steps=150, batch_size=8, lr=3e-3, warmup_steps=5, model_overrides=TINY_OVERRIDES,
                vocab_size=300, progress=False, log_every=10)
    base.update(kw)
    return Stage1Config(**base)
