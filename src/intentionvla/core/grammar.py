"""The compact reasoning's grammar, defined once: how a phrase is written (`compact_text`,
the annotator's), read (`compact_object`, `is_compact`) and enumerated (`compact_phrases`,
the constrained decoder's), so the three cannot drift apart.

    move <direction> to <object>    <direction>: [forward|backward] [left|right] [up|down], >= 1 word
    stay at <object>                 the end effector does not move

A policy whose pose head finds the objects its reasoning names (PolicyConfig.pose.namer
"reasoning") writes the pair first, what moves and where it goes:

    <target> to <destination>: move <direction> to <object>      (`paired_text`, `named_pair`,
                                                                   `paired_phrases`)

ECoT's chain ends with that line, so its pose head reads the pair from the chain it generates.

Directions are in the robot base frame (REP-103: +x forward, +y left, +z up). Objects are
named in words, lower case (`humanize`: "pencil_box" -> "pencil box").
"""
from __future__ import annotations

import itertools
import re
from collections.abc import Iterable

# Direction vocabulary: one (positive, negative) pair per base axis, in the order words combine.
AXIS_WORDS = (("forward", "backward"), ("left", "right"), ("up", "down"))
# Every non-empty direction: one optional word per axis, in AXIS_WORDS order (26 of them).
DIRECTIONS = tuple(" ".join(w for w in words if w)
                   for words in itertools.product(*[("", *pair) for pair in AXIS_WORDS]) if any(words))
OBJECT_PATTERN = "[a-z0-9]+(?: [a-z0-9]+)*"
_PHRASE = re.compile(rf"^(?:move (?:{'|'.join(sorted(DIRECTIONS, key=len, reverse=True))}) to "
                     rf"(?P<moved>{OBJECT_PATTERN})|stay at (?P<stayed>{OBJECT_PATTERN}))$")
PAIR_SEPARATOR = ": "
_PAIR = re.compile(rf"^(?P<target>{OBJECT_PATTERN}) to (?P<destination>{OBJECT_PATTERN}){PAIR_SEPARATOR}(?P<phrase>.*)$")


def humanize(name: str) -> str:
    """Object/task identifiers to words: "pencil_box" -> "pencil box"."""
    return " ".join(str(name).replace("_", " ").replace("-", " ").split()).lower()


def compact_text(direction: str, obj: str) -> str:
    """The phrase for a direction ("" when the end effector does not move) and an object."""
    if direction and direction not in DIRECTIONS:
        raise ValueError(f"not a direction of the grammar: {direction!r} (e.g. 'forward left up')")
    return f"move {direction} to {obj}" if direction else f"stay at {obj}"


def is_compact(text: str) -> bool:
    """Whether `text` is a compact reasoning of the grammar."""
    return _PHRASE.match(text) is not None


def compact_object(text: str) -> str:
    """The object a compact reasoning names: "move forward left to pencil box" -> "pencil box"
    (a paired reasoning's phrase's: "rag to hand: move down to hand" -> "hand")."""
    match = _PHRASE.match(pair_phrase(text))
    if match is None:
        raise ValueError(f"not a compact reasoning (expected 'move <direction> to <object>' or "
                         f"'stay at <object>'): {text!r}")
    return match["moved"] or match["stayed"]


def compact_phrases(objects: Iterable[str]) -> list[str]:
    """Every phrase of the grammar for these objects (humanized, duplicates dropped):
    26 directions + "stay at" per object."""
    objects = list(objects)
    names = list(dict.fromkeys(humanize(o) for o in objects))
    if not names or not all(re.fullmatch(OBJECT_PATTERN, n) for n in names):
        raise ValueError(f"need one or more object names of letters, digits and spaces, got {objects!r}")
    return [compact_text(d, obj) for obj in names for d in (*DIRECTIONS, "")]


def paired_text(target: str, destination: str, phrase: str) -> str:
    """A compact phrase led by the pair it serves: "phone to hand: move left to phone"."""
    if not is_compact(phrase):
        raise ValueError(f"not a compact reasoning: {phrase!r}")
    return f"{humanize(target)} to {humanize(destination)}{PAIR_SEPARATOR}{phrase}"


def named_pair(text: str) -> tuple[str, str] | None:
    """(target, destination) a paired reasoning names, or None for any other text. A chain of
    several lines (ECoT's, annotate.formats.ecot_text) names the pair its last line names."""
    match = _PAIR.match(text.rstrip("\n").rpartition("\n")[2])
    if match is None or not is_compact(match["phrase"]):
        return None
    return match["target"], match["destination"]


def pair_phrase(text: str) -> str:
    """The compact phrase of a paired reasoning (the text itself when it has no pair)."""
    match = _PAIR.match(text)
    return match["phrase"] if match is not None and is_compact(match["phrase"]) else text


def paired_phrases(objects: Iterable[str]) -> list[str]:
    """Every paired phrase for these objects: each ordered pair of two of them, then each
    compact phrase naming one of the two."""
    names = list(dict.fromkeys(humanize(o) for o in objects))
    if len(names) < 2:
        raise ValueError(f"a paired reasoning needs two or more objects, got {names}")
    return [f"{t} to {d}{PAIR_SEPARATOR}{phrase}" for t in names for d in names if t != d
            for phrase in compact_phrases([t, d])]
