"""Grammar-constrained greedy decoding with jump-forward over forced tokens.

The compact reasoning is one of a finite set of phrases (`core.grammar.compact_phrases`). Their
token ids, each followed by the end token, form a trie. Decoding walks the trie:

    one child   -> the token is forced: appended WITHOUT a model step
    several     -> the tokens appended since the last model step are fed in ONE forward
                   pass (a multi-token KV-cache extension) and the best allowed token wins

So a reasoning costs one model step per branching node on its path (`max_decode_steps`
at most), whatever its length in tokens, and it always parses. Tokens appended after the
last step are returned as pending: the engine feeds them together with the action
queries, in the query pass.
"""
from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass

import torch
from transformers import PreTrainedTokenizerBase


Trie = dict[int, "Trie"]  # token id -> the subtree after it; the end token maps to {}


@dataclass
class Decoded:
    """Outcome of a decode: kept ids (no end token), the unfed tail, model steps taken."""

    ids: list[int]
    pending: list[int]  # suffix of `ids` not yet in the KV cache
    stop_reason: str  # "end_token" | "max_tokens"
    steps: int  # forward passes of the model while decoding (prefill and query pass excluded)


class PhraseConstraint:
    """A trie of the phrases' token ids (+ end token); `decode` walks it greedily."""

    def __init__(self, phrases: Iterable[str], tokenizer: PreTrainedTokenizerBase, end_id: int):
        self.end_id = end_id
        self.trie: Trie = {}
        self.num_phrases = 0
        self.max_phrase_tokens = 0
        for phrase in phrases:
            ids = tokenizer(phrase, add_special_tokens=False)["input_ids"] if phrase else []
            if not ids:
                raise ValueError("reasoning choices must be non-empty strings")
            if end_id in ids:
                raise ValueError(f"reasoning choice {phrase!r} contains the end token")
            node = self.trie
            for token in ids:
                node = node.setdefault(token, {})
            node[end_id] = {}  # a complete phrase may end here
            self.num_phrases += 1
            self.max_phrase_tokens = max(self.max_phrase_tokens, len(ids))
        if not self.trie:
            raise ValueError("need at least one reasoning choice")
        self.max_decode_steps = _max_branch_points(self.trie, is_root=True)

    def allowed(self, prefix: list[int]) -> list[int]:
        """Token ids that may follow `prefix` (which must itself be a trie path)."""
        node = self.trie
        for token in prefix:
            if token not in node:
                raise ValueError(f"decoded tokens {prefix} left the phrase set")
            node = node[token]
        return list(node)

    def decode(self, logits: torch.Tensor, feed: Callable[[list[int]], torch.Tensor]) -> Decoded:
        """Greedy walk from the root. `logits` (V,) predict the first token (the prefill's);
        `feed(tokens)` extends the model's cache by `tokens` and returns the next-token
        logits (V,) after the last one. Equals unconstrained greedy decoding whenever
        the model's own argmax stays inside the phrase set."""
        node, ids, fed, steps = self.trie, [], 0, 0
        while True:
            allowed = list(node)
            if len(allowed) == 1:
                token = allowed[0]  # forced: jump forward without a model step
            else:
                if fed < len(ids):  # the logits are stale: feed the forced run in one pass
                    logits, fed, steps = feed(ids[fed:]), len(ids), steps + 1
                token = allowed[int(logits[allowed].argmax())]
            if token == self.end_id:
                return Decoded(ids, ids[fed:], "end_token", steps)
            ids.append(token)
            node = node[token]


def _max_branch_points(node: Trie, is_root: bool = False) -> int:
    """Most model steps on any root-to-end path: branching nodes, the root excepted
    (its choice uses the prefill's logits)."""
    below = max((_max_branch_points(child) for child in node.values()), default=0)
    return below + (len(node) > 1 and not is_root)
