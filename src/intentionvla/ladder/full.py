"""Rung 2: the full IntentionVLA policy (or a baseline, `policy_type`) made by the real
pipeline from the ladder's dataset: annotate, then the named recipe (train.recipe, as
`intentionvla train --config NAME` trains it), evaluated by the same harness, seeds and
chunk execution as the rungs below it.

    <out>/full-stage1/     stage-1 checkpoint (the VLM trained on the reasoning data)
    <out>/full/            the policy (and, for a recipe that refines its localizer,
                           <out>/full-stage2/ and the refinement's files beside it)
    <out>/full-train.json  wall seconds of each step (kept across resumes)

Every step resumes: annotation skips annotated episodes, each stage continues from its
train state, and a finished stage is only re-read.
"""
from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any


def annotate(dataset: Path, progress: bool = True) -> None:
    """Annotate the dataset (template reasoner, simulator detector) unless it is done."""
    from intentionvla.annotate.spatial import make_detector
    from intentionvla.annotate.intention import make_reasoner
    from intentionvla.annotate.pipeline import AnnotationPipeline, open_dataset

    AnnotationPipeline(dataset, open_dataset(dataset), make_reasoner("template"), make_detector("sim", None),
                       workers=1, progress=progress).run()


def train_full(cfg: Any, dataset: Path, out: Path) -> dict[str, Any]:
    """Train rung 2 into `out` (resumable) -> {"train_s", "stage1_s", "stage2_s", ...}:
    `cfg.recipe` at the ladder's seed."""
    from intentionvla.train.recipe import train_recipe

    annotate(dataset, cfg.progress)
    times = train_recipe(dataclasses.replace(cfg.recipe, seed=cfg.seed), dataset, out, policy_type=cfg.policy_type,
                         max_steps=cfg.max_steps, progress=cfg.progress)
    return {"train_s": round(sum(times.values()), 1), **times}
