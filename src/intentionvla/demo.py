"""`make demo`: the whole pipeline on the embedded default, as the CLI commands a user
would type (each is printed before it runs, so the demo doubles as a recipe).

record (sim, scripted expert) -> annotate (template reasoner, sim detector)
-> train stage 1 (the small preset: pretrained MobileNetV2 + SmolLM2-135M, its first
--lm-layers layers; --preset tiny: a random tiny Qwen2.5-VL) -> train stage 2 (queries +
connector + DiT, with the object_poses head) -> eval on every suite -> report (the paper's
tables).

Every step resumes: re-running after an interruption continues where it stopped.
Flags scale it up (more episodes, steps, trials, baselines).
"""
from __future__ import annotations

import shlex
import sys
import time
import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

from intentionvla.cli import error_line
from intentionvla.cli import main as cli_main
from intentionvla.core.atomic import read_json, write_json
from intentionvla.core.run_config import command_line, parse, pop_config, resolved
from intentionvla.core.schema import IMAGE_SIZE
from intentionvla.train.recipe import RECIPES, Recipe, recipe_fields, train_recipe

EVAL_SUITES = "id-direct,id-intention,unseen-instruction,novel-object,hri-static,hri-moving"
PROG = "python -m intentionvla.demo"
CONFIG_FILE = "demo.json"  # <out>/demo.json: the demo's resolved config and its command


@dataclass
class DemoConfig(Recipe):
    """`make demo`: record -> annotate -> stage 1 -> stage 2 -> eval -> report, each step
    printed as the command a user would type. `--config NAME` starts from a named recipe
    (train.recipe.RECIPES: tiny, demo, text-namer, demo-8-layers, reads-scene, sim-best,
    paper, paper-tiny, qwen2.5-vl) and its recording and evaluation settings; any flag then
    overrides it. The defaults are `make demo`'s: the `demo` recipe on 40 demonstrations per
    task with five hand looks, evaluated on the dev and the test suites."""

    out: str = "outputs/demo"  # output root
    episodes_per_task: int = 20
    # "varied": each recorded episode's hand is one of its appearances in sim/objects.yaml
    appearances: str = "varied"
    image_size: int = IMAGE_SIZE
    workers: int = 2
    trials: int = 4  # rollouts per task per dev suite
    suites: str = EVAL_SUITES  # comma list: the dev suites the policy and the baselines are evaluated on (the ablations: id-intention)
    test_suites: str = "all-test"  # the frozen test suites the main policy is also evaluated on, once ("": none; docs/evaluation.md)
    test_trials: int = 10  # rollouts per task per test suite
    baselines: str = ""  # comma list of extra policy types to train and evaluate (ecot, action-only, pi0), same data and recipe
    ablations: bool = False  # also the paper's ablations on id-intention: stage-1 data without intention / spatial / compact, and the VLM trained jointly


def _demo(recipe: str, **settings: Any) -> DemoConfig:
    return DemoConfig(**dataclasses.asdict(RECIPES[recipe]), **settings)


# Each recipe's demo: its recording and evaluation settings (the others are DemoConfig's).
DEMO_CONFIGS = {
    "tiny": _demo("tiny", appearances="fixed", episodes_per_task=1, image_size=112, trials=1, workers=1,
                  test_suites=""),
    # 40 a task: on the same stage 1, stage 2 on 40 instead of 20 took dev id-direct / unseen
    # wording from 10 / 8 to 15 / 13 of 24 (6 rollouts won, 1 lost on each)
    "demo": _demo("demo", episodes_per_task=40),
    "text-namer": _demo("text-namer", episodes_per_task=40),
    "demo-8-layers": _demo("demo-8-layers"),
    "reads-scene": _demo("reads-scene"),
    "sim-best": _demo("sim-best", episodes_per_task=30),
    "paper": _demo("paper", appearances="fixed"),
    "paper-tiny": _demo("paper-tiny", appearances="fixed", episodes_per_task=4),
    "qwen2.5-vl": _demo("qwen2.5-vl", appearances="fixed", episodes_per_task=30, trials=20),
}


def _parse(argv: list[str] | None) -> DemoConfig:
    try:
        name, argv = pop_config(sys.argv[1:] if argv is None else argv, DEMO_CONFIGS)
        cfg = parse(DemoConfig, argv, f"{PROG} [--config {'|'.join(DEMO_CONFIGS)}]", default=DEMO_CONFIGS[name])
        recipe_fields(cfg).validate()  # checked before the steps, not after stage 1
    except ValueError as exc:
        raise SystemExit(f"{PROG}: error: {exc}") from None
    return cfg


def _run(cmd: list[str]) -> None:
    """A command of the console script, as typed."""
    print(f"\n$ intentionvla {shlex.join(cmd)}", flush=True)
    start = time.perf_counter()
    rc = cli_main(cmd)
    if rc:
        raise SystemExit(f"demo step failed (exit {rc}): intentionvla {shlex.join(cmd)}")
    print(f"  ({time.perf_counter() - start:.0f} s)", flush=True)


def _announce(prog: str, cfg: Any) -> None:
    print(f"\n$ {command_line(prog, cfg)}", flush=True)


def _step(prog: str, cfg: Any, run: Callable[[Any], Any]) -> None:
    """A run config's command: printed as the command that reproduces it, then run (prog
    "": `run` announces its own commands)."""
    if prog:
        _announce(prog, cfg)
    start = time.perf_counter()
    try:
        run(cfg)
    except KeyboardInterrupt:
        raise SystemExit(f"interrupted (Ctrl-C); what was finished is kept: re-run `{PROG}` with the same "
                         f"flags to resume") from None
    except (ValueError, FileNotFoundError, KeyError, PermissionError) as exc:
        step = f"\n  the step: {command_line(prog, cfg)}" if prog else ""
        raise SystemExit(f"demo step failed: {error_line(exc)}{step}") from None
    print(f"  ({time.perf_counter() - start:.0f} s)", flush=True)


# label -> (policy type, stage-1 format dropped, stage 2 trains the VLM too, eval ablation tag)
ABLATIONS = {
    "intentionvla-no-intention": ("intentionvla", "intention", False, "no-intention"),
    "intentionvla-no-spatial": ("intentionvla", "spatial", False, "no-spatial"),
    "intentionvla-no-compact": ("action-only", "compact", False, "no-compact"),
    "intentionvla-vlm-and-expert": ("intentionvla", "", True, "vlm-and-expert"),
}


def _train_and_eval(cfg: DemoConfig, dataset: Path, out: Path, label: str, policy_type: str, *,
                    drop: str = "", train_vlm: bool = False, ablation: str = "",
                    suites: str | None = None) -> Path:
    from intentionvla.eval.cli import run as run_eval
    from intentionvla.eval.config import EvalConfig

    main_policy = label == "intentionvla"
    # The joint-training ablation shares the main stage 1; the data ablations have their own.
    stage1 = out / ("intentionvla-stage1" if train_vlm else f"{label}-stage1")
    policy = out / ("policy" if main_policy else f"policy-{label}")
    results = out / ("results.json" if main_policy else f"results-{label}.json")
    _step("", None, lambda _: train_recipe(recipe_fields(cfg), dataset, policy, stage1, policy_type=policy_type,
                                             drop=drop, train_vlm=train_vlm, announce=_announce))
    if results.exists():  # evaluated before: keep it (delete the file to re-run)
        print(f"\n(results exist, skipping: {results})")
        return results
    runs = [(suites or cfg.suites, cfg.trials, results.with_name(results.stem + "-dev.json"))]
    if main_policy and cfg.test_suites:
        runs.append((cfg.test_suites, cfg.test_trials, results.with_name(results.stem + "-test.json")))
    for suite, trials, path in runs:
        if not path.exists():
            _step("intentionvla eval", EvalConfig(
                policy=str(policy), suite=suite, trials=trials, seed=cfg.seed, steps_per_chunk=cfg.steps_per_chunk,
                ablation=ablation or None, workers=cfg.workers, label=label, json=str(path)), run_eval)
    write_json(results, merge_results([read_json(path, "results file") for _, _, path in runs]))
    return results


def merge_results(parts: list[dict[str, Any]]) -> dict[str, Any]:
    """One results file from evaluations of one policy on other suites (dev, then test):
    the suites and trials of each, the first one's config with every part's under `parts`."""
    merged = {"suites": {}, "trials": [], "config": dict(parts[0]["config"])}
    for part in parts:
        merged["suites"].update(part["suites"])
        merged["trials"] += part.get("trials", [])
    merged["config"]["suites"] = list(merged["suites"])
    merged["config"]["parts"] = [{k: part["config"].get(k) for k in ("suites", "trials", "seed")} for part in parts]
    return merged


def main(argv: list[str] | None = None) -> int:
    cfg = _parse(argv)
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    write_json(out / CONFIG_FILE, {"config": resolved(cfg), "command": command_line(PROG, cfg)})
    dataset = out / "dataset"
    start = time.perf_counter()
    _run(["sim", "record", "--suite", "train", "--episodes-per-task",
          str(cfg.episodes_per_task), "--out", str(dataset), "--seed", str(cfg.seed),
          "--workers", str(cfg.workers), "--image-size", str(cfg.image_size), "--appearances", cfg.appearances])
    _run(["annotate", str(dataset), "--reasoner", "template", "--detector", "sim",
          "--workers", str(cfg.workers), "--json", str(out / "annotation_summary.json")])
    # The main policy is also the ablations' reference: full data, only the action expert.
    results = [_train_and_eval(cfg, dataset, out, "intentionvla", "intentionvla", ablation="full,expert-only")]
    for name in filter(None, (b.strip() for b in cfg.baselines.split(","))):
        results.append(_train_and_eval(cfg, dataset, out, name, name))
    if cfg.ablations:
        for label, (policy_type, drop, train_vlm, tag) in ABLATIONS.items():
            results.append(_train_and_eval(cfg, dataset, out, label, policy_type, drop=drop, train_vlm=train_vlm,
                                           ablation=tag, suites="id-intention"))
    _run(["report", *map(str, results), "--out", str(out / "report")])
    print((out / "report" / "report.md").read_text() if (out / "report" / "report.md").exists()
          else "")
    print(f"demo finished in {(time.perf_counter() - start) / 60:.1f} min; policy in "
          f"{out / 'policy'}, results in {out / 'results.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
