"""Two policies on the same rollouts: per suite, each model's successes, the rollouts only
one of them succeeds on, and the exact McNemar test of those (two-sided binomial on the
discordant pairs). A trial is matched by (suite, task, trial index), and matching seeds and
instructions are checked, so the difference is the policy's alone.

    python benchmarks/paired_trials.py A B [--suites id-direct,id-intention]

A and B: an `intentionvla eval --json` results file (its "trials") or an eval trial log
(JSONL, one trial a line, as `intentionvla ladder` writes next to each rung).
"""
from __future__ import annotations

import argparse
import json
from math import comb
from pathlib import Path


def load_trials(path: str) -> dict[tuple[str, str, int], dict]:
    """(suite, task, trial) -> the trial record, from a results JSON or a JSONL trial log."""
    text = Path(path).read_text()
    try:
        records = json.loads(text)["trials"]
    except (json.JSONDecodeError, KeyError, TypeError):
        records = [json.loads(line) for line in text.splitlines() if line.strip()]
    return {(r["suite"], r["task"], int(r["trial"])): r for r in records}


def mcnemar_p(only_a: int, only_b: int) -> float:
    """Two-sided exact McNemar p-value of the discordant counts."""
    n = only_a + only_b
    if n == 0:
        return 1.0
    tail = sum(comb(n, i) for i in range(min(only_a, only_b) + 1)) / 2 ** n
    return min(1.0, 2 * tail)


def compare(a: dict, b: dict, suites: list[str] | None = None) -> dict[str, dict]:
    """Per suite the paired counts of the trials both files hold."""
    shared = sorted(set(a) & set(b))
    out = {}
    for suite in suites or sorted({k[0] for k in shared}):
        keys = [k for k in shared if k[0] == suite]
        mismatched = [k for k in keys if (a[k]["seed"], a[k]["instruction"]) != (b[k]["seed"], b[k]["instruction"])]
        if mismatched:
            raise ValueError(f"{suite}: {len(mismatched)} trials differ in seed or instruction, e.g. {mismatched[0]}")
        only_a = sum(a[k]["success"] and not b[k]["success"] for k in keys)
        only_b = sum(b[k]["success"] and not a[k]["success"] for k in keys)
        out[suite] = {"trials": len(keys), "a": sum(bool(a[k]["success"]) for k in keys),
                      "b": sum(bool(b[k]["success"]) for k in keys), "only_a": only_a, "only_b": only_b,
                      "mcnemar_p": mcnemar_p(only_a, only_b)}
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("a")
    parser.add_argument("b")
    parser.add_argument("--suites", default="", help="comma list (default: every suite both hold)")
    args = parser.parse_args()
    rows = compare(load_trials(args.a), load_trials(args.b), [s for s in args.suites.split(",") if s] or None)
    for suite, r in rows.items():
        print(f"{suite:>20}: A {r['a']}/{r['trials']}  B {r['b']}/{r['trials']}  only A {r['only_a']}  "
              f"only B {r['only_b']}  exact McNemar p = {r['mcnemar_p']:.3f}")


if __name__ == "__main__":
    main()
