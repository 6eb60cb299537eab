"""`make demo`: the whole pipeline on the embedded default, as the CLI commands a user
would type (each is printed before it runs, so the demo doubles as a recipe).

record (sim, scripted expert) -> annotate (template reasoner, sim detector)
-> train stage 1 (tiny Qwen2.5-VL; --preset small: pretrained MobileNetV2 + SmolLM2-135M,
its first --lm-layers layers) -> train stage 2 (queries + connector + DiT; --object-poses
adds the object_poses head) -> eval on every suite -> report (the paper's tables).

Every step resumes: re-running after an interruption continues where it stopped.
Flags scale it up (more episodes, steps, trials, baselines).
"""
from __future__ import annotations

import argparse
import json
import shlex
import sys
import time
from pathlib import Path

from intentionvla.cli import main as cli_main
from intentionvla.core.schema import IMAGE_SIZE
from intentionvla.model.action_space import ACTION_SPACES
from intentionvla.model.configuration_intentionvla import CPU_LM_LAYERS, lm_layers_override

EVAL_SUITES = "id-direct,id-intention,unseen-instruction,novel-object,hri-static,hri-moving"


def _parse(argv: list[str] | None) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="python -m intentionvla.demo", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", default="outputs/demo", help="output root")
    p.add_argument("--episodes-per-task", type=int, default=4)
    p.add_argument("--image-size", type=int, default=IMAGE_SIZE)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--preset", choices=("tiny", "small"), default="tiny",
                   help="VLM backbone: tiny (random Qwen2.5-VL, fast) or small (pretrained MobileNetV2 + SmolLM2-135M)")
    p.add_argument("--lm-layers", type=int, default=CPU_LM_LAYERS,
                   help="small preset: keep the pretrained LM's first N decoder layers (0: all 30)")
    # Where the ladder's rung 2 acts, it departs from the paper (docs/results.md, sections
    # 7-9): the action expert also reads the objects' poses, which the VLM's query states
    # name and a localizer finds in a frozen CNN map. Off (the paper's setting) by default.
    p.add_argument("--object-poses", action="store_true",
                   help="the policy's object_poses head (off: the paper's setting)")
    p.add_argument("--lora", action="store_true", help="stage 1 trains LoRA adapters, not the whole VLM")
    p.add_argument("--stage1-steps", type=int, default=600)
    # Stage 2's budget is what the ladder's rung 0 (the same action expert on true state)
    # needed to act (docs/results.md, section 5): less leaves the action expert under-fit.
    p.add_argument("--stage2-steps", type=int, default=5600)
    p.add_argument("--stage2-batch-size", type=int, default=64)
    p.add_argument("--stage2-lr", type=float, default=5e-4)
    p.add_argument("--stage2-noise-samples", type=int, default=1)
    p.add_argument("--trials", type=int, default=4, help="rollouts per task per suite")
    p.add_argument("--steps-per-chunk", type=int, default=8,
                   help="actions executed from each predicted chunk before re-planning")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--use-state", action="store_true",
                   help="condition the action expert on the robot state (proprioception) too")
    # The action space and sampling rung 0 measured best (docs/results.md, section 5); the
    # paper's per-step deltas and sampled DDIM stay one flag away.
    p.add_argument("--action-space", choices=ACTION_SPACES, default="relative",
                   help="what a chunk step means: 'relative' targets or the paper's per-step 'delta'")
    p.add_argument("--ddim-init-noise", type=float, default=0.0,
                   help="scale of the noise DDIM starts from (0 = deterministic, 1 = sampled as the paper)")
    p.add_argument("--baselines", default="",
                   help="comma list of extra policy types to train and evaluate "
                        "(ecot, action-only); they share the dataset and the recipe")
    p.add_argument("--ablations", action="store_true",
                   help="also train and evaluate (on id-intention) the paper's ablations: "
                        "stage-1 data without intention / spatial / compact reasoning, and "
                        "stage 2 with the VLM trained jointly")
    return p.parse_args(argv)


def _run(cmd: list[str]) -> None:
    print(f"\n$ intentionvla {shlex.join(cmd)}", flush=True)
    start = time.perf_counter()
    rc = cli_main(cmd)
    if rc:
        raise SystemExit(f"demo step failed (exit {rc}): intentionvla {shlex.join(cmd)}")
    print(f"  ({time.perf_counter() - start:.0f} s)", flush=True)


# label -> (policy type, stage-1 --drop, stage-2 flags, eval --ablation tag)
ABLATIONS = {
    "intentionvla-no-intention": ("intentionvla", "intention", [], "no-intention"),
    "intentionvla-no-spatial": ("intentionvla", "spatial", [], "no-spatial"),
    "intentionvla-no-compact": ("action-only", "compact", [], "no-compact"),
    "intentionvla-vlm-and-expert": ("intentionvla", "", ["--train-vlm"], "vlm-and-expert"),
}


def _model_config(args) -> dict:
    """PolicyConfig overrides the demo's flags set at stage 1 (stage 2 inherits them)."""
    return {"action_space": args.action_space, "ddim_init_noise": args.ddim_init_noise,
            "object_poses": args.object_poses, **({"use_state": True} if args.use_state else {}),
            **lm_layers_override(args.preset, args.lm_layers)}


def _train_and_eval(args, dataset: Path, out: Path, label: str, policy_type: str, *,
                    drop: str = "", stage2_flags: tuple[str, ...] = (), ablation: str = "",
                    suites: str = EVAL_SUITES) -> Path:
    main_policy = label == "intentionvla"
    # The joint-training ablation shares the main stage 1; the data ablations have their own.
    stage1 = out / ("intentionvla-stage1" if stage2_flags else f"{label}-stage1")
    policy = out / ("policy" if main_policy else f"policy-{label}")
    results = out / ("results.json" if main_policy else f"results-{label}.json")
    _run(["train", "stage1", "--dataset", str(dataset), "--preset", args.preset,
          "--policy-type", policy_type, "--out", str(stage1), *(["--drop", drop] if drop else []),
          "--model-overrides", json.dumps(_model_config(args)),
          "--steps", str(args.stage1_steps), *(["--lora"] if args.lora else []), "--seed", str(args.seed),
          "--resume"])
    _run(["train", "stage2", "--dataset", str(dataset), "--init", str(stage1),
          "--out", str(policy), "--steps", str(args.stage2_steps), *stage2_flags,
          "--batch-size", str(args.stage2_batch_size), "--n-noise-samples", str(args.stage2_noise_samples),
          "--lr", str(args.stage2_lr), "--warmup-steps", "200",
          "--seed", str(args.seed), "--resume"])
    if results.exists():  # evaluated before: keep it (delete the file to re-run)
        print(f"\n(results exist, skipping: {results})")
        return results
    _run(["eval", "--policy", str(policy), "--suite", suites,
          "--trials", str(args.trials), "--seed", str(args.seed),
          "--steps-per-chunk", str(args.steps_per_chunk), *(["--ablation", ablation] if ablation else []),
          "--workers", str(args.workers), "--label", label, "--json", str(results)])
    return results


def main(argv: list[str] | None = None) -> int:
    args = _parse(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    dataset = out / "dataset"
    start = time.perf_counter()
    _run(["sim", "record", "--suite", "train", "--episodes-per-task",
          str(args.episodes_per_task), "--out", str(dataset), "--seed", str(args.seed),
          "--workers", str(args.workers), "--image-size", str(args.image_size)])
    _run(["annotate", str(dataset), "--reasoner", "template", "--detector", "sim",
          "--workers", str(args.workers), "--json", str(out / "annotation_summary.json")])
    # The main policy is also the ablations' reference: full data, only the action expert.
    results = [_train_and_eval(args, dataset, out, "intentionvla", "intentionvla",
                               ablation="full,expert-only")]
    for name in filter(None, (b.strip() for b in args.baselines.split(","))):
        results.append(_train_and_eval(args, dataset, out, name, name))
    if args.ablations:
        for label, (policy_type, drop, flags, tag) in ABLATIONS.items():
            results.append(_train_and_eval(args, dataset, out, label, policy_type, drop=drop,
                                           stage2_flags=tuple(flags), ablation=tag,
                                           suites="id-intention"))
    _run(["report", *map(str, results), "--out", str(out / "report")])
    print((out / "report" / "report.md").read_text() if (out / "report" / "report.md").exists()
          else "")
    print(f"demo finished in {(time.perf_counter() - start) / 60:.1f} min; policy in "
          f"{out / 'policy'}, results in {out / 'results.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
