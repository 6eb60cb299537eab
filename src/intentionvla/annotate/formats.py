"""The reasoning formats rendered as stage-1 training samples (IntentionVLA's three, or
the ECoT chain), and the reasoning stage 2 puts before the queries. Prompts: core.prompts.

Every sample is (image, prompt) -> target, the image being the frame's front camera
(``dataset.frame(e, i)``). Texts are short and regular (the tiny model has a small vocab):

- intention: ``1. <said>\\n2. <meant>\\n3. <object>\\n4. <goal>``
- spatial:   ``<summary> gripper (u, v). <target> [x1, y1, x2, y2]. actions t t t t t t``
- compact:   ``<target> to <destination>: move <direction> to <object>`` (the sidecar's compact
  phrase, ``move ...`` / ``stay at <object>``, led by the pair the episode moves; core.grammar)
- ecot:      the intention chain, then the spatial line
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable

import numpy as np

from intentionvla.core.atomic import read_parquet
from intentionvla.core.grammar import compact_object, paired_text
from intentionvla.core.policy_types import STAGE1_FORMATS
from intentionvla.core.prompts import prompt_for



@dataclass(frozen=True)
class Stage1Sample:
    episode_index: int
    frame_index: int
    kind: str  # a reasoning format (core.prompts.PROMPTS)
    prompt: str
    target: str
    # the target is the first words of a longer text (a counterfactual pair: "rag to hand:"):
    # trained without the end token, so what would follow is left untaught
    open_ended: bool = False


def intention_text(row: dict) -> str:
    steps = json.loads(row["intention_chain"])
    return "\n".join(f"{i}. {s}" for i, s in enumerate(steps, 1))


def _finite(values: Iterable[float]) -> bool:
    return all(v is not None and math.isfinite(v) for v in values)


def spatial_text(row: dict) -> str:
    uv, box = row["ee_uv"], row["target_box"]
    gripper = (f"gripper ({round(uv[0])}, {round(uv[1])})."
               if row["ee_in_view"] and _finite(uv) else "gripper out of view.")
    target = (f"{row['target_name']} [{', '.join(str(round(v)) for v in box)}]."
              if _finite(box) else f"{row['target_name']} not found.")
    actions = "actions " + " ".join(str(int(t)) for t in row["delta_tokens"])
    return f"{row['intention_summary']} {gripper} {target} {actions}"


def ecot_text(row: dict) -> str:
    """The ECoT baseline's full chain, generated before actions: the intention, the spatial
    line, then the paired compact move (what moves, where it goes: the pair its pose head
    locates, core.grammar.named_pair)."""
    return f"{intention_text(row)}\n{spatial_text(row)}\n{compact_text_of(row)}"


def compact_text_of(row: dict) -> str:
    """The compact reasoning a policy writes: the pair (what moves, where it goes), then the
    sidecar's phrase; a clear error for a sidecar annotated before the placement's name."""
    if "placement_name" not in row:
        raise ValueError("the reasoning sidecar has no placement_name (annotated by an older version): re-run "
                         "`intentionvla annotate DATASET`")
    return paired_text(row["target_name"], row["placement_name"], row["compact_reasoning"])


_RENDER = {"intention": intention_text, "spatial": spatial_text, "compact": compact_text_of, "ecot": ecot_text}
REASONING_FORMATS = tuple(_RENDER)  # the formats that render (core.prompts.PROMPTS has their prompts)


def load_reasoning(dataset_root: str | Path) -> list[dict]:
    """Rows of ``<dataset>/annotations/reasoning.parquet``, sorted by (episode, frame)."""
    path = Path(dataset_root) / "annotations" / "reasoning.parquet"
    if not path.is_file():
        raise FileNotFoundError(f"no reasoning sidecar at {path}: run `intentionvla annotate {dataset_root}`")
    rows = read_parquet(path).to_pylist()
    return sorted(rows, key=lambda r: (r["episode_index"], r["frame_index"]))


def render_stage1_samples(dataset_root: str | Path, drop: Iterable[str] = (),
                          formats: Iterable[str] = STAGE1_FORMATS) -> list[Stage1Sample]:
    """All stage-1 samples: one per frame and kept format of `formats` (a policy type's
    stage1_formats). ``drop`` removes some of them (the paper's ablations:
    ``("intention",)``, ``("spatial",)``, ``("compact",)``)."""
    formats, drop = tuple(formats), set(drop)
    unknown = drop - set(formats)
    if unknown:
        raise ValueError(f"cannot drop formats {sorted(unknown)}: this policy type trains {list(formats)}")
    kinds = [k for k in formats if k not in drop]
    return [
        Stage1Sample(row["episode_index"], row["frame_index"], kind,
                     prompt_for(kind, row["instruction"]), _RENDER[kind](row))
        for row in load_reasoning(dataset_root) for kind in kinds
    ]


def counterfactual_pairs(dataset_root: str | Path, share: float, seed: int = 0) -> list[Stage1Sample]:
    """Compact samples that teach the pair to come from the words, not the scene: for a
    share of the frames, that frame's instruction shown with the image of a frame of another
    episode (drawn at random), and as target only the pair the instruction asks for ("rag to
    hand:", open-ended: the move that would follow on that image is not known). Each image
    then goes with many instructions and each instruction with many scenes; without them a
    VLM trained on a few hundred scenes can name the pair from the scene it memorized with
    its instruction, which says nothing on a new scene."""
    from intentionvla.core.grammar import PAIR_SEPARATOR, humanize

    if not 0.0 <= share <= 1.0:
        raise ValueError(f"the counterfactual pairs' share must be in [0, 1], got {share}")
    rows = load_reasoning(dataset_root)
    episodes = np.array([int(r["episode_index"]) for r in rows])
    if share == 0.0 or len(set(episodes.tolist())) < 2:
        return []
    rng = np.random.default_rng(seed)
    out = []
    for r in rows:
        if rng.random() >= share:
            continue
        others = np.flatnonzero(episodes != int(r["episode_index"]))
        shown = rows[int(others[rng.integers(len(others))])]
        pair = f"{humanize(r['target_name'])} to {humanize(r['placement_name'])}{PAIR_SEPARATOR.rstrip()}"
        out.append(Stage1Sample(int(shown["episode_index"]), int(shown["frame_index"]), "compact",
                                prompt_for("compact", r["instruction"]), pair, open_ended=True))
    return out


def reasoning_for(dataset_root: str | Path, kind: str = "compact") -> dict[tuple[int, int], str]:
    """{(episode_index, frame_index): the reasoning of format `kind`} (stage 2: a policy
    type's `reasoning`, "compact" or "ecot")."""
    if kind not in _RENDER:
        raise ValueError(f"unknown reasoning format {kind!r} (one of {sorted(_RENDER)})")
    return {(int(r["episode_index"]), int(r["frame_index"])): _RENDER[kind](r) for r in load_reasoning(dataset_root)}


def annotated_object_poses(dataset_root: str | Path) -> dict[int, np.ndarray]:
    """{episode_index: (T, 10) float32}: the sidecar's hindsight object poses
    (annotate.motion.hindsight_poses), a clear error for a sidecar annotated without them."""
    rows = load_reasoning(dataset_root)
    if rows and "object_poses" not in rows[0]:
        raise ValueError(f"the reasoning sidecar of {dataset_root} has no object_poses (annotated by an older "
                         f"version): re-run `intentionvla annotate {dataset_root}`")
    poses: dict[int, list] = {}
    for r in rows:
        poses.setdefault(int(r["episode_index"]), []).append(r["object_poses"])
    return {e: np.asarray(p, dtype=np.float32) for e, p in poses.items()}


def episode_objects(dataset_root: str | Path) -> dict[int, tuple[str, str]]:
    """{episode_index: (object, destination)}: the first and the last object an episode's
    compact reasoning names ("move ... to phone" then "move ... to hand")."""
    named: dict[int, list[str]] = {}
    for r in load_reasoning(dataset_root):
        names = named.setdefault(int(r["episode_index"]), [])
        name = compact_object(r["compact_reasoning"])
        if not names or names[-1] != name:
            names.append(name)
    single = sorted(e for e, names in named.items() if len(set(names)) < 2)
    if single:
        raise ValueError(f"the compact reasoning of episode(s) {single[:5]} names one object only; an episode "
                         f"must name the object it moves and then where it goes")
    return {e: (names[0], names[-1]) for e, names in named.items()}


def pose_objects(dataset_root: str | Path) -> list[str]:
    """Sorted names of every object an episode moves or moves to (PolicyConfig.pose_objects)."""
    return sorted({name for pair in episode_objects(dataset_root).values() for name in pair})

