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
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

from intentionvla.cli import error_line
from intentionvla.cli import main as cli_main
from intentionvla.core.atomic import read_json, write_json
from intentionvla.core.run_config import command_line, parse, resolved
from intentionvla.core.schema import IMAGE_SIZE
from intentionvla.model.configuration_intentionvla import CPU_LM_LAYERS, POSE_NAMERS, lm_layers_override

EVAL_SUITES = "id-direct,id-intention,unseen-instruction,novel-object,hri-static,hri-moving"
PROG = "python -m intentionvla.demo"
CONFIG_FILE = "demo.json"  # <out>/demo.json: the demo's resolved config and its command
# The demo's stage 1, whose VLM reads the scene (docs/results.md, sections 34-35): the LM's
# first 2 layers and each format's share of the batches
READS_SCENE_LM_LAYERS = 2
READS_SCENE_FORMAT_WEIGHTS = {"intention": 0.25, "spatial": 2.0, "compact": 1.0}


@dataclass
class DemoConfig:
    """`make demo`: record -> annotate -> stage 1 -> stage 2 -> eval -> report, each step
    printed as the command a user would type (a recipe). `--config NAME` starts from a
    named config (DEMO_CONFIGS: tiny, demo, reasoning-names, demo-8-layers, reads-scene, paper-tiny, qwen2.5-vl); any flag
    then overrides it. The defaults are `make demo`'s: the small preset, a stage 1 whose VLM
    reads the scene, the object-pose head learning the objects' poses from the annotation
    (no simulator truth) and told them by a text namer, evaluated on the dev and the test
    suites (docs/results.md has its time and rates)."""

    out: str = "outputs/demo"  # output root
    preset: str = "small"  # the VLM backbone: small (pretrained MobileNetV2 + SmolLM2-135M, from wheels) | tiny (random Qwen2.5-VL, fast) | qwen2.5-vl (--model-path)
    model_path: str | None = None  # backbone qwen2.5-vl: a local Hugging Face Qwen2.5-VL dir
    mixed_precision: str = "no"  # training: no | bf16 (autocast; for GPUs and AMX CPUs)
    episodes_per_task: int = 20
    # "varied": each recorded episode's hand is one of its appearances in sim/objects.yaml,
    # which is what lets the pose head find the HRI suites' person's hand (docs/results.md, section 15)
    appearances: str = "varied"
    image_size: int = IMAGE_SIZE
    workers: int = 2
    lm_layers: int = READS_SCENE_LM_LAYERS  # small preset: keep the pretrained LM's first N decoder layers (0: all 30)
    # Where the ladder's rung 2 acts, it departs from the paper (docs/results.md, sections
    # 7-12): the action expert also reads the objects' poses, which the VLM names and a
    # localizer finds in a frozen CNN map. Off is the paper's setting (config paper-tiny).
    object_poses: bool = True  # the policy's object_poses head (off: the paper's setting)
    # What names the head's objects: "text", a sentence encoder's reading of the instruction,
    # fitted in stage 2; "reasoning", the pair the policy's own decoded reasoning names
    # ("phone to hand: move ..."; config reasoning-names: its 2-layer VLM names the pair right
    # on 9 of 24 first id-direct calls and it acts on 12.5%, docs/results.md, so it is not the
    # default yet); "vlm", a classifier over the prompt's states (config reads-scene)
    pose_namer: str = "text"
    lora: bool = False  # stage 1 trains LoRA adapters, not the whole VLM
    # 1,000 steps of the first 2 layers: the image probe's gap >= 0.3 nats/token on the compact
    # and spatial formats (700 fall short; docs/results.md, section 34)
    stage1_steps: int = 1000
    # each stage-1 format's share of the batches ({}: all equal, as the paper trains them)
    stage1_format_weights: dict[str, float] = field(default_factory=lambda: dict(READS_SCENE_FORMAT_WEIGHTS))
    stage1_group_formats: bool = True  # stage-1 batches of one format each (less padding)
    stage1_freeze_embeddings: bool = True  # stage 1 leaves the LM's pretrained vocabulary matrix frozen
    # 1,600 stage-2 steps (section 17 trained 2,000: cut to keep the reading stage 1 inside
    # the budget, section 35)
    stage2_steps: int = 1600
    stage2_batch_size: int = 64
    stage2_lr: float = 5e-4
    stage2_noise_samples: int = 1
    stage2_frame_stride: int = 2  # stage 2 trains on every k-th frame of each episode (the caches cost k times less)
    trials: int = 4  # rollouts per task per dev suite
    suites: str = EVAL_SUITES  # comma list: the dev suites the policy and the baselines are evaluated on (the ablations: id-intention)
    test_suites: str = "all-test"  # the frozen test suites the main policy is also evaluated on, once ("": none; docs/evaluation.md)
    test_trials: int = 10  # rollouts per task per test suite
    steps_per_chunk: int = 8  # actions executed from each predicted chunk before re-planning
    seed: int = 0
    use_state: bool = True  # condition the action expert on the robot state (proprioception) too
    # The action space and sampling rung 0 measured best (docs/results.md, section 5); the
    # paper's per-step deltas and sampled DDIM stay one flag away.
    action_space: str = "relative"  # what a chunk step means: relative targets or the paper's per-step delta
    ddim_init_noise: float = 0.0  # scale of the noise DDIM starts from (0: deterministic, 1: sampled as the paper)
    baselines: str = ""  # comma list of extra policy types to train and evaluate (ecot, action-only, pi0), same data and recipe
    ablations: bool = False  # also the paper's ablations on id-intention: stage-1 data without intention / spatial / compact, and the VLM trained jointly


def _paper_stage1() -> dict[str, Any]:
    """The paper's stage 1: every format in equal share, mixed batches, the whole LM trained."""
    return dict(stage1_format_weights={}, stage1_group_formats=False, stage1_freeze_embeddings=False)


# The paper's setting (no object_poses head, the robot state not read, one hand model) with
# the budget rung 0 needed to act (docs/results.md, section 5), on a given backbone.
_PAPER = dict(object_poses=False, pose_namer="vlm", use_state=False, appearances="fixed", stage1_steps=600,
              stage2_steps=5600, stage2_frame_stride=1, **_paper_stage1())

# The named configs `--config NAME` starts from:
#   tiny: every stage at toy scale on the tiny backbone, minutes (what the slow tests run);
#   demo: `make demo`, the default (the small pretrained backbone, a stage 1 that reads the
#   scene, the pose head with the text namer, its poses learned from the annotation, five hands);
#   reasoning-names: the same, the pose head finding the objects the policy's own decoded
#   reasoning names (IntentionVLA as the paper means it; 12.5% on id-direct, docs/results.md);
#   demo-8-layers: the default before section 35 (the LM's first 8 layers, 100 stage-1 steps
#   of the paper's mix, the VLM's classifier names; section 17), whose VLM barely reads the scene;
#   reads-scene: section 34's demo, the VLM's classifier naming and 2,000 stage-2 steps (33% on id-direct);
#   paper-tiny: the paper's setting on the random tiny backbone (the demo before section 17: 0%);
#   qwen2.5-vl: the paper's backbone and setting, bf16 (needs --model-path and a GPU; not run on
#   this project's CPU machines).
DEMO_CONFIGS = {
    "tiny": DemoConfig(preset="tiny", object_poses=False, pose_namer="vlm", use_state=False, appearances="fixed",
                       episodes_per_task=1, image_size=112, stage1_steps=2, stage2_steps=2, stage2_batch_size=4,
                       stage2_frame_stride=1, trials=1, workers=1, test_suites="", **_paper_stage1()),
    "demo": DemoConfig(),
    "reasoning-names": DemoConfig(pose_namer="reasoning"),
    "demo-8-layers": DemoConfig(lm_layers=CPU_LM_LAYERS, stage1_steps=100, stage2_steps=2000, pose_namer="vlm",
                                **_paper_stage1()),
    "reads-scene": DemoConfig(pose_namer="vlm", stage2_steps=2000),
    "paper-tiny": DemoConfig(preset="tiny", episodes_per_task=4, **_PAPER),
    "qwen2.5-vl": DemoConfig(preset="qwen2.5-vl", mixed_precision="bf16", lora=True, episodes_per_task=30,
                             trials=20, **{**_PAPER, "stage1_steps": 2000}),
}


def _parse(argv: list[str] | None) -> DemoConfig:
    argv = list(sys.argv[1:] if argv is None else argv)
    name = "demo"
    for i, word in enumerate(argv):  # the named config gives the defaults the other flags override
        if word == "--config":
            if i + 1 >= len(argv):
                raise SystemExit(f"{PROG}: --config needs a name: {', '.join(DEMO_CONFIGS)}")
            name = argv[i + 1]
            del argv[i:i + 2]
            break
        if word.startswith("--config="):
            name = word.split("=", 1)[1]
            del argv[i]
            break
    if name not in DEMO_CONFIGS:
        raise SystemExit(f"{PROG}: --config must be one of {', '.join(DEMO_CONFIGS)}, got {name!r}")
    cfg = parse(DemoConfig, argv, f"{PROG} [--config {'|'.join(DEMO_CONFIGS)}]", default=DEMO_CONFIGS[name])
    if cfg.pose_namer not in POSE_NAMERS:  # checked before the steps, not after stage 1
        raise SystemExit(f"{PROG}: --pose-namer must be one of {', '.join(POSE_NAMERS)}, got {cfg.pose_namer!r}")
    if cfg.pose_namer != "vlm" and not cfg.object_poses:
        raise SystemExit(f"{PROG}: --pose-namer {cfg.pose_namer} names the object_poses head's objects: it needs "
                         f"--object-poses True")
    return cfg


def _run(cmd: list[str]) -> None:
    """An argparse command of the console script, as typed."""
    print(f"\n$ intentionvla {shlex.join(cmd)}", flush=True)
    start = time.perf_counter()
    rc = cli_main(cmd)
    if rc:
        raise SystemExit(f"demo step failed (exit {rc}): intentionvla {shlex.join(cmd)}")
    print(f"  ({time.perf_counter() - start:.0f} s)", flush=True)


def _step(prog: str, cfg: Any, run: Callable[[Any], Any]) -> None:
    """A run config's command: printed as the command that reproduces it, then run."""
    print(f"\n$ {command_line(prog, cfg)}", flush=True)
    start = time.perf_counter()
    try:
        run(cfg)
    except KeyboardInterrupt:
        raise SystemExit(f"interrupted (Ctrl-C); what was finished is kept: re-run `{PROG}` with the same "
                         f"flags to resume") from None
    except (ValueError, FileNotFoundError, KeyError, PermissionError) as exc:
        raise SystemExit(f"demo step failed: {error_line(exc)}\n  the step: {command_line(prog, cfg)}") from None
    print(f"  ({time.perf_counter() - start:.0f} s)", flush=True)


# label -> (policy type, stage-1 format dropped, stage 2 trains the VLM too, eval ablation tag)
ABLATIONS = {
    "intentionvla-no-intention": ("intentionvla", "intention", False, "no-intention"),
    "intentionvla-no-spatial": ("intentionvla", "spatial", False, "no-spatial"),
    "intentionvla-no-compact": ("action-only", "compact", False, "no-compact"),
    "intentionvla-vlm-and-expert": ("intentionvla", "", True, "vlm-and-expert"),
}


def _model_config(cfg: DemoConfig) -> dict:
    """PolicyConfig overrides the demo's flags set at stage 1 (stage 2 inherits them)."""
    return {"action_space": cfg.action_space, "ddim_init_noise": cfg.ddim_init_noise,
            "object_poses": cfg.object_poses, **({"use_state": True} if cfg.use_state else {}),
            **lm_layers_override(cfg.preset, cfg.lm_layers)}


def _stage1_config(cfg: DemoConfig, dataset: Path, out: Path, policy_type: str, drop: str = ""):
    """The `train stage1` run of one of the demo's policies."""
    from intentionvla.train.stage1 import Stage1Config

    return Stage1Config(
        out=str(out), dataset=str(dataset), preset=cfg.preset, model_path=cfg.model_path,
        mixed_precision=cfg.mixed_precision, policy_type=policy_type,
        drop=[drop] if drop else [], model_overrides=_model_config(cfg), steps=cfg.stage1_steps, lora=cfg.lora,
        format_weights=cfg.stage1_format_weights, group_formats=cfg.stage1_group_formats,
        freeze_embeddings=cfg.stage1_freeze_embeddings, seed=cfg.seed, resume=True)


def _stage2_config(cfg: DemoConfig, dataset: Path, init: Path, out: Path, train_vlm: bool = False):
    """The `train stage2` run of one of the demo's policies, from its stage-1 checkpoint `init`."""
    from intentionvla.train.stage2 import Stage2Config

    return Stage2Config(
        out=str(out), dataset=str(dataset), init=str(init), steps=cfg.stage2_steps, train_vlm=train_vlm,
        batch_size=cfg.stage2_batch_size, n_noise_samples=cfg.stage2_noise_samples, lr=cfg.stage2_lr,
        warmup_steps=200, frame_stride=cfg.stage2_frame_stride, seed=cfg.seed, mixed_precision=cfg.mixed_precision,
        namer="" if cfg.pose_namer == "vlm" else cfg.pose_namer, steps_per_chunk=cfg.steps_per_chunk, resume=True)


def _train_and_eval(cfg: DemoConfig, dataset: Path, out: Path, label: str, policy_type: str, *,
                    drop: str = "", train_vlm: bool = False, ablation: str = "",
                    suites: str | None = None) -> Path:
    from intentionvla.eval.cli import run as run_eval
    from intentionvla.eval.config import EvalConfig
    from intentionvla.train.stage1 import run_stage1
    from intentionvla.train.stage2 import run_stage2

    main_policy = label == "intentionvla"
    # The joint-training ablation shares the main stage 1; the data ablations have their own.
    stage1 = out / ("intentionvla-stage1" if train_vlm else f"{label}-stage1")
    policy = out / ("policy" if main_policy else f"policy-{label}")
    results = out / ("results.json" if main_policy else f"results-{label}.json")
    _step("intentionvla train stage1", _stage1_config(cfg, dataset, stage1, policy_type, drop), run_stage1)
    _step("intentionvla train stage2", _stage2_config(cfg, dataset, stage1, policy, train_vlm), run_stage2)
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
