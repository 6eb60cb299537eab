"""How much a trained VLM relies on the image: the stage-1 cross-entropy of each reasoning
format with the true frame, with a frame of another episode (same distribution, wrong
content) and with a blank image.

    image_reliance(policy, dataset, samples=200, seed=0) ->
        {format: {"true": ce, "shuffled": ce, "blank": ce, "samples": n}}

A model that reads the scene has true << shuffled on the formats that depend on it
(spatial, compact); true ~= shuffled means it predicts the formats' marginal
distribution from the text alone, whatever its training loss.
"""
from __future__ import annotations

from collections import defaultdict

import numpy as np
import torch
from tqdm.auto import tqdm

from .data import Stage1Dataset

IMAGE_VARIANTS = ("true", "shuffled", "blank")


def _other_episode(dataset: Stage1Dataset, index: int, rng: np.random.Generator) -> int:
    episode = dataset.samples[index].episode_index
    for _ in range(100):
        j = int(rng.integers(len(dataset)))
        if dataset.samples[j].episode_index != episode:
            return j
    raise ValueError("image_reliance needs a dataset with at least two episodes")


@torch.no_grad()
def image_reliance(policy, dataset: Stage1Dataset, samples: int = 200, seed: int = 0,
                   progress: bool = True) -> dict[str, dict[str, float]]:
    """Mean per-token cross-entropy per format and image variant over `samples` samples."""
    if samples < 1:
        raise ValueError(f"samples must be >= 1, got {samples}")
    rng = np.random.default_rng(seed)
    picks = rng.choice(len(dataset), size=min(samples, len(dataset)), replace=False)
    totals: dict[str, dict[str, float]] = defaultdict(lambda: dict.fromkeys(IMAGE_VARIANTS, 0.0))
    counts: dict[str, int] = defaultdict(int)
    was_training = policy.training
    policy.eval()
    for i in tqdm(picks, desc="probe image", disable=not progress):
        example = dataset[int(i)]
        shuffled = dataset[_other_episode(dataset, int(i), rng)].image
        images = {"true": example.image, "shuffled": shuffled, "blank": np.zeros_like(example.image)}
        for name, image in images.items():
            batch = policy.build_lm_batch([image], [example.prompt], [example.target])
            totals[example.kind][name] += float(policy.lm_loss(batch))
        counts[example.kind] += 1
    policy.train(was_training)
    return {kind: {**{k: v / counts[kind] for k, v in sums.items()}, "samples": counts[kind]}
            for kind, sums in sorted(totals.items())}
