"""Does the arm follow the reasoning? (`intentionvla eval --intervene-object distractor`,
after ECoT's interventions on the reasoning.)

At every policy call the policy first decodes its reasoning; the object that reasoning
names as where the arm goes (a compact phrase's object, unless it is the task's
placement, and a paired reasoning's target; in a free-form chain every mention of the
task's target) is replaced by a distractor present in the scene, the rest kept, and the
policy acts on the edited text. Each call is two policy calls (decode, then act on the
edit); a policy whose noise follows its call count draws other noise than unedited.
The rollout records which object the gripper grasps first; a policy that follows its
reasoning grasps the substituted distractor (`followed_rate` in the results).
"""
from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from intentionvla.core.grammar import (compact_object, compact_text, humanize, is_compact, named_pair, pair_phrase,
                                       paired_text)

INTERVENTIONS = ("distractor",)
SUBSTITUTE_STREAM = 0x696E  # the substitute's draw: a stream of the trial's seed of its own


def check_intervention(value: str | None) -> str | None:
    if value is not None and value not in INTERVENTIONS:
        raise ValueError(f"--intervene-object must be one of {', '.join(INTERVENTIONS)}, got {value!r}")
    return value


def pick_substitute(object_names: Sequence[str], movable: Sequence[bool], seed: int) -> str:
    """A graspable distractor of the scene (object_names[2:], the task's two first), drawn
    from the trial's seed."""
    pool = [n for n, m in zip(object_names[2:], movable[2:]) if m]
    if not pool:
        raise ValueError(f"no graspable distractor in the scene {list(object_names)} to intervene with")
    return pool[int(np.random.default_rng([int(seed), SUBSTITUTE_STREAM]).integers(len(pool)))]


def edit_reasoning(text: str, target: str, substitute: str, placement: str) -> str:
    """`text` with the object it sends the arm to (see the module doc) named `substitute`;
    a paired reasoning ("phone to hand: move ... to phone") also gets it as its target."""
    target, substitute, placement = humanize(target), humanize(substitute), humanize(placement)
    chain, newline, last = text.rpartition("\n")
    if newline:  # a chain (ECoT's): its lines one by one, the last one the paired move
        return f"{edit_reasoning(chain, target, substitute, placement)}\n{edit_reasoning(last, target, substitute, placement)}"
    pair = named_pair(text)
    if pair is not None:
        moved = pair[0] if pair[0] == placement else substitute
        return paired_text(moved, pair[1], edit_reasoning(pair_phrase(text), pair[0], substitute, placement))
    if is_compact(text):
        named = compact_object(text)
        if named == placement:
            return text
        direction = text[len("move "):-len(f" to {named}")] if text.startswith("move ") else ""
        return compact_text(direction, substitute)
    return re.sub(rf"\b{re.escape(target)}\b", substitute, text)


def intervened_reply(policy: Any, observation: Mapping[str, Any], target: str, substitute: str,
                     placement: str) -> tuple[dict[str, Any], str]:
    """Decode, edit, act on the edited reasoning: (the acting reply, the decoded text)."""
    decoded = str(policy.infer(dict(observation)).get("reasoning", ""))
    edited = edit_reasoning(decoded, target, substitute, placement)
    return policy.infer({**observation, "reasoning": edited}), decoded


def followed_rate(records: Sequence[Mapping[str, Any]]) -> float | None:
    """Share of intervened rollouts whose first grasp is the substituted object (None: none intervened)."""
    intervened = [r for r in records if "intervention" in r]
    if not intervened:
        return None
    return float(np.mean([r.get("first_grasp") == r["intervention"]["substitute"] for r in intervened]))
