"""The results file: per-trial records aggregated into suite/task success rates.

Schema (JSON)::

    {"suites": {suite: {"success_rate": float, "interval95": [low, high], "successes": int,
                        "grasp_rate": float, "placed_rate": float,
                        "closest_approach_m": float, "trials": int,
                        "mean_inference_s": float,
                        "tasks": {task_id: {"success_rate": float, "interval95": [low, high],
                                            "successes": int, "grasp_rate": float,
                                            "placed_rate": float, "closest_approach_m": float,
                                            "trials": int}}}},
     "config": {"label", "policy", "policy_type", "ablation", "suites", "trials", "seed",
                "steps_per_chunk", "steps_per_chunk_from" (given, checkpoint, server
                or default), "temporal_ensemble", "max_steps", "versions",
                "hardware", "date", ...},
     "trials": [{"suite", "task", "instruction", "instruction_kind", "trial", "seed",
                 "success", "steps", "inference_calls", "mean_inference_s",
                 "reasoning" (the first chunk's), "grasped", "first_grasp" (the first object
                 held between both fingers, or null), "min_target_distance_m",
                 "start_target_distance_m", "placed", "final_placement_distance_m",
                 "final_state" (7,)}, ...]}

With `eval --intervene-object`, each trial also has "intervention" {"kind", "substitute",
"decoded"} and each suite "followed_rate": the share of its rollouts whose first grasp is
the substitute (eval.intervention).

Success, grasp and placed rates are fractions in [0, 1]; the report shows them as
percentages. `interval95` is the success rate's 95% Wilson score interval. The grasp rate (target grasped at some point of the trial) and the placed
rate (target on / in the placement object at some point, released or not) measure partial
progress; files written before they existed lack them, and the report shows "-" for them.
"""
from __future__ import annotations

import os
from collections.abc import Iterable
from typing import Any

import numpy as np

from intentionvla.core.atomic import read_json, write_json
from intentionvla.eval.intervention import followed_rate

# The evaluation suites of the paper's layout, in report order; `all` expands to them so
# that results stay per suite. Each has a frozen test twin (`<suite>-test`, `all-test`).
EVAL_SUITES = ("id-direct", "id-intention", "unseen-instruction", "novel-object", "hri-static", "hri-moving")
TEST_SUFFIX = "-test"
TEST_SUITES = tuple(s + TEST_SUFFIX for s in EVAL_SUITES)
WILSON_Z = 1.959964  # the normal quantile of a two-sided 95% interval


def wilson_interval(successes: int, trials: int, z: float = WILSON_Z) -> list[float]:
    """The Wilson score interval [low, high] of a success fraction (fractions in [0, 1])."""
    if trials < 1 or not 0 <= successes <= trials:
        raise ValueError(f"need 0 <= successes <= trials and trials >= 1, got {successes}/{trials}")
    p, n = successes / trials, trials
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * np.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    low = 0.0 if successes == 0 else float(max(0.0, centre - half))
    high = 1.0 if successes == trials else float(min(1.0, centre + half))
    return [low, high]

# Ablation tags a results file may carry in config["ablation"] (see report.py).
PRETRAIN_ABLATIONS = {
    "full": "Full data",
    "no-intention": "w/o intention reason",
    "no-spatial": "w/o spatial reason",
    "no-compact": "w/o compact reasoning",
}
FINETUNE_ABLATIONS = {
    "vlm-and-expert": "VLM & action expert",
    "expert-only": "Only action expert",
}
ABLATION_TAGS = {**PRETRAIN_ABLATIONS, **FINETUNE_ABLATIONS}


def parse_ablation_tags(value: str | Iterable[str] | None) -> list[str]:
    """`"full,expert-only"` or a list -> validated tag list (unknown tags raise)."""
    if value is None:
        return []
    tags = [t.strip() for t in (value.split(",") if isinstance(value, str) else value)]
    tags = [t for t in tags if t]
    unknown = [t for t in tags if t not in ABLATION_TAGS]
    if unknown:
        raise ValueError(
            f"unknown ablation tag(s) {unknown}; choose from {sorted(ABLATION_TAGS)}"
        )
    return tags


def summarize_trials(trials: list[dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """Per-trial records -> {suite: {success_rate, grasp_rate, trials, mean_inference_s, tasks}}.

    Suites and tasks keep the order in which they first appear. The suite's
    mean_inference_s averages over every policy call of the suite (not over trials).
    grasp_rate (placed_rate; closest_approach_m, the median closest gripper-to-target
    distance) is left out where a trial lacks "grasped" ("placed", "min_target_distance_m"):
    older records.
    """
    suites: dict[str, dict[str, Any]] = {}
    for rec in trials:
        s = suites.setdefault(rec["suite"], {**_counts(), "infer_s": 0.0, "calls": 0, "tasks": {}})
        t = s["tasks"].setdefault(rec["task"], _counts())
        for acc in (s, t):
            acc["successes"] += int(bool(rec["success"]))
            acc["trials"] += 1
            for flag in ("grasped", "placed"):
                if flag in rec:
                    acc[flag].append(bool(rec[flag]))
            if rec.get("min_target_distance_m") is not None:
                acc["closest"].append(float(rec["min_target_distance_m"]))
        s["infer_s"] += rec["mean_inference_s"] * rec["inference_calls"]
        s["calls"] += rec["inference_calls"]
    summary = {
        name: {
            **_rates(s),
            "mean_inference_s": s["infer_s"] / s["calls"] if s["calls"] else 0.0,
            "inference_calls": s["calls"],
            "tasks": {task: _rates(t) for task, t in s["tasks"].items()},
        }
        for name, s in suites.items()
    }
    for name, entry in summary.items():  # intervened rollouts: does the arm follow the reasoning?
        followed = followed_rate([r for r in trials if r["suite"] == name])
        if followed is not None:
            entry["followed_rate"] = followed
    return summary


def _counts() -> dict[str, Any]:
    return {"successes": 0, "trials": 0, "grasped": [], "placed": [], "closest": []}


def _rates(acc: dict[str, Any]) -> dict[str, Any]:
    """Rates of one accumulator; a progress metric only where every trial reports it."""
    rates = {"success_rate": acc["successes"] / acc["trials"], "trials": acc["trials"],
             "successes": acc["successes"], "interval95": wilson_interval(acc["successes"], acc["trials"])}
    for flag, rate in (("grasped", "grasp_rate"), ("placed", "placed_rate")):
        if len(acc[flag]) == acc["trials"]:
            rates[rate] = float(np.mean(acc[flag]))
    if len(acc["closest"]) == acc["trials"]:
        rates["closest_approach_m"] = float(np.median(acc["closest"]))
    return rates


def validate_results(results: Any, source: str = "results") -> dict[str, Any]:
    """Check the parts of the schema the report relies on; return the dict."""
    if not isinstance(results, dict) or not isinstance(results.get("suites"), dict):
        raise ValueError(f"{source}: not an eval results file (no 'suites' mapping)")
    for suite, entry in results["suites"].items():
        for key in ("success_rate", "trials", "tasks"):
            if not isinstance(entry, dict) or key not in entry:
                raise ValueError(f"{source}: suite {suite!r} lacks {key!r}")
        for task, t in entry["tasks"].items():
            if not isinstance(t, dict) or "success_rate" not in t or "trials" not in t:
                raise ValueError(f"{source}: suite {suite!r} task {task!r} lacks success_rate/trials")
    if not isinstance(results.get("config", {}), dict):
        raise ValueError(f"{source}: 'config' must be a mapping")
    return results


def load_results(path: str | os.PathLike) -> dict[str, Any]:
    """Read and validate one results JSON file."""
    return validate_results(read_json(path, "results file"), str(path))


def write_results(path: str | os.PathLike, results: dict[str, Any]) -> None:
    write_json(path, results)
