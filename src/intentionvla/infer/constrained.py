"""Constrained greedy decoding: the reasoning must be one of a finite set of phrases.

The phrases' token ids form a trie; at each step only the children of the current node
(and the end token once a whole phrase is read) may be chosen. Greedy decoding then
always yields a parseable phrase in at most `max_phrase_tokens` steps: fixed latency.
"""
from __future__ import annotations

import itertools
from collections.abc import Iterable

from transformers import PreTrainedTokenizerBase

from ..annotate.motion import AXIS_WORDS


class PhraseConstraint:
    """Next allowed token ids given the tokens decoded so far."""

    def __init__(self, phrases: Iterable[str], tokenizer: PreTrainedTokenizerBase, end_id: int):
        self.end_id = end_id
        self.trie: dict[int, dict] = {}
        self.max_phrase_tokens = 0
        for phrase in phrases:
            ids = tokenizer(phrase, add_special_tokens=False)["input_ids"]
            if not ids:
                raise ValueError("reasoning choices must be non-empty strings")
            node = self.trie
            for token in ids:
                node = node.setdefault(token, {})
            node[end_id] = {}  # a complete phrase may end here
            self.max_phrase_tokens = max(self.max_phrase_tokens, len(ids))
        if not self.trie:
            raise ValueError("need at least one reasoning choice")

    def allowed(self, prefix: list[int]) -> list[int]:
        """Token ids that may follow `prefix` (which must itself be a trie path)."""
        node = self.trie
        for token in prefix:
            if token not in node:
                raise ValueError(f"decoded tokens {prefix} left the phrase set")
            node = node[token]
        return list(node)


def compact_phrases(objects: Iterable[str]) -> list[str]:
    """Every compact reasoning of the annotation grammar for these objects:
    "move <[forward|backward] [left|right] [up|down]> to <object>" and "stay at <object>"."""
    directions = [" ".join(w for w in words if w)
                  for words in itertools.product(*[("", *pair) for pair in AXIS_WORDS])]
    phrases = []
    for obj in objects:
        phrases += [f"move {d} to {obj}" for d in directions if d] + [f"stay at {obj}"]
    return phrases
