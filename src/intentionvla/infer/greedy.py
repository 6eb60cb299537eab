"""Free greedy decoding (ECoT's chains, or any policy decoded without its grammar), with
drafts looked up in an earlier decode.

A control step's chain mostly repeats the previous step's: the intention part is the
same, the spatial part moves a few numbers. So before each model step the decoder looks
up the latest tokens in a *source* (the episode's previous chain), guesses that what
followed them there follows here too, and feeds its last token and the guess in one
pass (prompt-lookup decoding). It keeps the guess up to the first token the model's own
argmax disagrees with and drops the rest from the cache. A kept token is one the model
would have chosen, so the chain is the one-step-a-token greedy chain; only the floating
point of a T-token pass against T one-token passes differs, which can flip an argmax at
a near tie. With no source, or one that never matches, it is one step a token.
"""
from __future__ import annotations

from collections.abc import Callable, Sequence

import torch

from .constrained import Decoded

MAX_NGRAM = 3  # longest suffix of the decoded tokens looked up in the source
DRAFT_TOKENS = 16  # most tokens guessed per model step


def lookup(ids: Sequence[int], source: Sequence[int], max_ngram: int = MAX_NGRAM,
           length: int = DRAFT_TOKENS) -> list[int]:
    """The up to `length` tokens that followed, in `source`, the longest suffix of `ids`
    (at most `max_ngram` tokens) found there; of several matches the one nearest the same
    place in the sequence (chains line up). [] when no suffix occurs."""
    ids, source = list(ids), list(source)
    for n in range(min(max_ngram, len(ids)), 0, -1):
        tail = ids[-n:]
        ends = [s + n for s in range(len(source) - n) if source[s:s + n] == tail]  # each has a successor
        if ends:
            end = min(ends, key=lambda e: (abs(e - len(ids)), -e))
            return source[end:end + length]
    return []


def greedy_decode(logits: torch.Tensor, score: Callable[[list[int]], torch.Tensor],
                  rewind: Callable[[int], None], stop_ids: set[int], budget: int,
                  vocab: torch.Tensor | None = None, source: Sequence[int] = (),
                  draft_tokens: int = DRAFT_TOKENS) -> Decoded:
    """Greedy decoding from `logits` (V,) (or (K,) of `vocab` (K,)'s token ids), the
    next-token logits after the prompt. `score(tokens)` feeds `tokens` into the cache in
    one pass and returns the logits after each (T, V) (or (T, K)); `rewind(n)` drops the
    cache's last n tokens. Stops at a `stop_ids` token (not kept, not fed) or after
    `budget` tokens (the last one not fed: it is `pending`, for the query pass)."""
    if budget <= 0:
        return Decoded([], [], "max_tokens", 0)

    def pick(rows: torch.Tensor) -> list[int]:  # (..., V|K) logits -> the argmax token ids
        best = rows.argmax(-1).reshape(-1)
        return (best if vocab is None else vocab[best]).tolist()

    ids: list[int] = []
    steps = 0
    token = pick(logits)[0]
    while True:
        if token in stop_ids:
            return Decoded(ids, [], "end_token", steps)
        ids.append(token)
        if len(ids) == budget:
            return Decoded(ids, ids[-1:], "max_tokens", steps)
        guess = []
        for t in lookup(ids, source, length=draft_tokens)[:budget - 1 - len(ids)]:  # fed tokens stay within budget - 1
            if t in stop_ids:
                break
            guess.append(t)
        predicted = pick(score([token] + guess))  # predicted[i] follows guess[:i]
        steps += 1
        kept = 0
        while kept < len(guess) and guess[kept] == predicted[kept]:
            kept += 1
        if kept < len(guess):
            rewind(len(guess) - kept)
        ids.extend(guess[:kept])
        token = predicted[kept]
