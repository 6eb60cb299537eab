"""Named training recipes, defined once (openpi's named training configs are the model):
`intentionvla train --config NAME`, `make demo` and the ladder's rung 2 all train a
`Recipe` from `RECIPES` with `train_recipe`. A recipe is stage 1, stage 2 and, where it
says so, the refinement of the pose head's localizer on the policy's own rollouts, on any
annotated LeRobot v3.0 dataset. Every step resumes: a finished stage is only re-read.

    intentionvla train --config demo --dataset DS --out DIR [--stage2-steps 800 ...]

    DIR/stage1/    the stage-1 checkpoint (the VLM trained on the reasoning data)
    DIR/policy/    the policy: stage 2 (queries, connector, DiT on the frozen VLM)
    DIR/policy-train.json  wall seconds of each step (kept across resumes)
  a recipe that refines its localizer also writes DIR/policy-stage2/ (stage 2), its rollouts
  on the in-distribution suites at seed + 1 (DIR/policy-rollout-poses.safetensors), and with
  grounding scenes DIR/policy-refined/ and DIR/policy-grounding.safetensors.

What each recipe needs from the dataset: images, robot state, actions, instructions and
the annotation sidecar (`intentionvla annotate`); `pose_labels "environment_state"` (the
simulator's `sim-best`) also its `observation.environment_state`, and the refinement the
simulator (its rollouts).
"""
from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from intentionvla.core.atomic import read_json, write_json
from intentionvla.core.policy_types import PolicyTypeName

# each stage-1 format's share of the batches in the recipe whose 2-layer VLM reads the scene
READS_SCENE_FORMAT_WEIGHTS = {"intention": 0.25, "spatial": 2.0, "compact": 1.0}
TIMES_FILE = "train.json"
SAVE_EVERY = 100  # steps between the stages' checkpoints (a crash loses at most this many)
ROLLOUT_POSES = "rollout-poses.safetensors"
GROUNDING_FRAMES = "grounding.safetensors"
REFINE_SUITES = ("id-direct", "id-intention")  # the policy's own rollouts, on the training distribution


@dataclass
class Recipe:
    """How a policy is trained: the backbone, stage 1, stage 2 and the pose head's
    refinement. The defaults are `make demo`'s (the `demo` recipe)."""

    preset: str = "small"  # the VLM backbone: small (pretrained MobileNetV2 + SmolLM2-135M, from wheels) | tiny (random Qwen2.5-VL, fast) | qwen2.5-vl (--model-path)
    model_path: str | None = None  # preset qwen2.5-vl: a local Hugging Face Qwen2.5-VL dir
    mixed_precision: str = "no"  # training: no | bf16 (autocast; for GPUs and AMX CPUs)
    lm_layers: int = 2  # small preset: keep the pretrained LM's first N decoder layers (0: all 30)
    lora: bool = False  # stage 1 trains LoRA adapters, not the whole VLM
    # the action expert also reads the two objects' poses, which a localizer finds in a frozen
    # CNN map (PolicyConfig.pose; off is the paper's setting)
    object_poses: bool = True
    # what names the pose head's objects (PolicyConfig.pose.namer): "reasoning", the pair the
    # policy's own decoded reasoning names; "text", a sentence encoder over the instruction
    # fitted in stage 2; "vlm", a classifier over the prompt's states
    pose_namer: str = "reasoning"
    pose_readout: str = "joint"  # each object's height and yaw from both objects' features (joint) or its own (per-object)
    use_state: bool = True  # the action expert reads the robot state (proprioception) too
    action_space: str = "relative"  # what a chunk step means: relative targets or the paper's per-step delta
    ddim_init_noise: float = 0.0  # scale of the noise DDIM starts from (0: deterministic, 1: sampled as the paper)
    stage1_steps: int = 1000  # stage-1 optimizer steps (the VLM on the reasoning formats)
    stage1_batch_size: int = 8  # stage-1 samples per step
    stage1_lr: float = 1e-4  # stage-1 peak learning rate
    # each stage-1 format's share of the batches ({}: all equal, as the paper trains them)
    stage1_format_weights: dict[str, float] = field(default_factory=lambda: dict(READS_SCENE_FORMAT_WEIGHTS))
    stage1_group_formats: bool = True  # stage-1 batches of one format each (less padding)
    stage1_freeze_embeddings: bool = True  # stage 1 leaves the LM's pretrained vocabulary matrix frozen
    # extra compact samples (this share of the frames): a frame's instruction on another
    # episode's image, its pair alone as target: the reasoning's pair then comes from the words
    stage1_counterfactual_pairs: float = 1.0
    stage2_steps: int = 1600  # stage-2 optimizer steps (queries, connector, DiT; the VLM frozen)
    stage2_batch_size: int = 64  # stage-2 samples per step
    stage2_lr: float = 5e-4  # stage-2 peak learning rate (after the warm-up)
    stage2_warmup_steps: int = 200
    stage2_noise_samples: int = 1
    stage2_frame_stride: int = 2  # stage 2 trains on every k-th frame of each episode
    # the pose head's labels: "annotation" (the sidecar's poses read from the robot state in
    # hindsight: any LeRobot dataset) or "environment_state" (the simulator's true poses)
    pose_labels: str = "annotation"
    steps_per_chunk: int = 8  # actions executed from each predicted chunk before re-planning (saved in the checkpoint)
    refine_localizer: bool = False  # refine the pose head's localizer on the policy's own rollouts (the simulator)
    refine_trials: int = 6  # rollouts per in-distribution task and suite, at seed + 1
    refine_steps: int = 1200  # the localizer's fine-tuning steps (batches of 64)
    refine_readout: str = ""  # "per-object": split a joint readout as it refines; "": keep it
    # then teach the pose head object kinds from this many scripted grounding scenes and name
    # the objects by a text namer (0: not)
    ground_scenes: int = 0
    text_encoder: str = ""  # the text namer's sentence encoder folder ("": all-MiniLM-L6-v2 from its wheel)
    seed: int = 0  # training seed (and the refinement's rollouts: seed + 1)

    def validate(self) -> None:
        from intentionvla.model.action_space import ACTION_SPACES
        from intentionvla.model.configuration_intentionvla import PRESETS
        from intentionvla.model.object_poses.config import POSE_NAMERS, POSE_READOUTS

        for name, value, known in (("preset", self.preset, tuple(PRESETS)),
                                   ("mixed-precision", self.mixed_precision, ("no", "bf16")),
                                   ("pose-namer", self.pose_namer, POSE_NAMERS),
                                   ("pose-readout", self.pose_readout, POSE_READOUTS),
                                   ("action-space", self.action_space, ACTION_SPACES),
                                   ("pose-labels", self.pose_labels, ("annotation", "environment_state")),
                                   ("refine-readout", self.refine_readout, ("", "per-object"))):
            if value not in known:
                raise ValueError(f"--{name} must be one of {', '.join(map(repr, known))}, got {value!r}")
        for name in ("stage1_steps", "stage1_batch_size", "stage2_steps", "stage2_batch_size", "stage2_noise_samples",
                     "stage2_frame_stride", "steps_per_chunk", "refine_trials", "refine_steps"):
            if getattr(self, name) < 1:
                raise ValueError(f"--{name.replace('_', '-')} must be >= 1, got {getattr(self, name)}")
        if self.lm_layers < 0 or self.ground_scenes < 0 or self.stage2_warmup_steps < 0:
            raise ValueError("--lm-layers, --ground-scenes and --stage2-warmup-steps must be >= 0")
        if self.pose_namer != "vlm" and not self.object_poses:
            raise ValueError(f"--pose-namer {self.pose_namer} names the pose head's objects: it needs "
                             "--object-poses (or --pose-namer vlm)")
        if self.refine_localizer and not self.object_poses:
            raise ValueError("--refine-localizer refines the pose head's localizer: add --object-poses")
        if (self.refine_readout or self.ground_scenes) and not self.refine_localizer:
            raise ValueError("--refine-readout and --ground-scenes are steps of the refinement: add --refine-localizer")
        if self.refine_localizer and self.pose_labels != "environment_state":
            raise ValueError("--refine-localizer trains on the simulator's poses of its rollouts: it needs "
                             "--pose-labels environment_state")
        if self.preset == "qwen2.5-vl" and not self.model_path:
            raise ValueError("--preset qwen2.5-vl needs --model-path (a local Hugging Face checkpoint dir)")


def _paper_stage1() -> dict[str, Any]:
    """The paper's stage 1: every format in equal share, mixed batches, the whole LM trained,
    no counterfactual pairs."""
    return dict(stage1_format_weights={}, stage1_group_formats=False, stage1_freeze_embeddings=False,
                stage1_counterfactual_pairs=0.0)


# The paper's setting (no pose head, the robot state not read) with the budget the
# ladder's rung 0 needed to act.
_PAPER = dict(object_poses=False, pose_namer="vlm", use_state=False, stage1_steps=600, stage2_steps=5600,
              stage2_frame_stride=1, **_paper_stage1())

# The demo's stage 1 learns the pair its reasoning names at 4x the default learning rate
# (at 1e-4 it named the right pair on 14 / 19 / 14 of 24 dev first frames, at 4e-4 on 24 / 24 / 17).
_DEMO_STAGE1 = dict(stage1_lr=4e-4)

# The named recipes (docs/training.md says what each needs and how it scores):
#   tiny: every stage at toy scale on the random tiny backbone, minutes (the slow tests);
#   demo: `make demo`'s, the default: the small pretrained backbone's first 2 LM layers, a
#     stage 1 whose VLM reads the scene and learns the pair from the words (counterfactual
#     pairs), the pose head finding the two objects the policy's own decoded reasoning names
#     and learning their poses from the annotation (no simulator truth);
#   text-namer: demo's, the pose head told its objects by a text namer over the instruction
#     (a sentence encoder fitted in stage 2; the reasoning does not steer it);
#   demo-8-layers: the LM's first 8 layers, 100 stage-1 steps of the paper's mix, the VLM's
#     classifier naming; reads-scene: demo's stage 1 with the VLM's classifier naming;
#   sim-best: the simulator's best recipe (the ladder's rung 2: 8 layers, the pose head on the
#     simulator's poses, refined on its rollouts with a per-object readout, 300 grounding scenes);
#   paper: the paper's setting on the small backbone; paper-tiny: on the tiny one;
#   qwen2.5-vl: the paper's backbone and setting, bf16, LoRA (needs --model-path and a GPU).
RECIPES: dict[str, Recipe] = {
    "tiny": Recipe(preset="tiny", object_poses=False, pose_namer="vlm", use_state=False, stage1_steps=2,
                   stage2_steps=2, stage2_batch_size=4, stage2_warmup_steps=0, stage2_frame_stride=1,
                   **_paper_stage1()),
    "demo": Recipe(**_DEMO_STAGE1),
    "text-namer": Recipe(pose_namer="text", stage1_counterfactual_pairs=0.0, **_DEMO_STAGE1),
    "demo-8-layers": Recipe(lm_layers=8, stage1_steps=100, stage2_steps=2000, pose_namer="vlm", **_paper_stage1()),
    "reads-scene": Recipe(pose_namer="vlm", stage2_steps=2000, stage1_counterfactual_pairs=0.0),
    "sim-best": Recipe(lm_layers=8, pose_namer="vlm", stage1_steps=300, stage2_steps=4000, stage2_frame_stride=1,
                       pose_labels="environment_state", refine_localizer=True, refine_readout="per-object",
                       ground_scenes=300, **_paper_stage1()),
    "paper": Recipe(**_PAPER),
    "paper-tiny": Recipe(preset="tiny", **_PAPER),
    "qwen2.5-vl": Recipe(preset="qwen2.5-vl", mixed_precision="bf16", lora=True, **{**_PAPER, "stage1_steps": 2000}),
}


def recipe_fields(cfg: Any) -> Recipe:
    """The Recipe part of a config that extends it (TrainConfig, DemoConfig)."""
    return Recipe(**{f.name: getattr(cfg, f.name) for f in dataclasses.fields(Recipe)})


def beside(out: Path, name: str) -> Path:
    """<out>-<name>: where a step's output belonging to checkpoint `out` is kept next to it."""
    return out.parent / f"{out.name}-{name}"


def policy_overrides(recipe: Recipe) -> dict[str, Any]:
    """The PolicyConfig fields the recipe sets at stage 1 (stage 2 inherits them)."""
    from intentionvla.model.configuration_intentionvla import lm_layers_override

    head = {"pose": {"readout": recipe.pose_readout}} if recipe.object_poses else {}  # its objects: the dataset's
    return {"action_space": recipe.action_space, "ddim_init_noise": recipe.ddim_init_noise,
            **head, **({"use_state": True} if recipe.use_state else {}),
            **lm_layers_override(recipe.preset, recipe.lm_layers)}


def stage1_config(recipe: Recipe, dataset: Path, out: Path, policy_type: str = "intentionvla",
                  drop: str = "", progress: bool = True):
    """The recipe's `train stage1` run."""
    from .stage1 import Stage1Config

    return Stage1Config(
        out=str(out), dataset=str(dataset), preset=recipe.preset, model_path=recipe.model_path,
        mixed_precision=recipe.mixed_precision, policy_type=policy_type, drop=[drop] if drop else [],
        model_overrides=policy_overrides(recipe), steps=recipe.stage1_steps, batch_size=recipe.stage1_batch_size,
        lr=recipe.stage1_lr, lora=recipe.lora, format_weights=recipe.stage1_format_weights,
        group_formats=recipe.stage1_group_formats, freeze_embeddings=recipe.stage1_freeze_embeddings,
        counterfactual_pairs=recipe.stage1_counterfactual_pairs,
        seed=recipe.seed, resume=True, progress=progress, save_every=SAVE_EVERY)


def stage2_config(recipe: Recipe, dataset: Path, init: Path, out: Path, train_vlm: bool = False,
                  progress: bool = True):
    """The recipe's `train stage2` run, from its stage-1 checkpoint `init`."""
    from .stage2 import Stage2Config

    return Stage2Config(
        out=str(out), dataset=str(dataset), init=str(init), steps=recipe.stage2_steps, train_vlm=train_vlm,
        batch_size=recipe.stage2_batch_size, n_noise_samples=recipe.stage2_noise_samples, lr=recipe.stage2_lr,
        warmup_steps=recipe.stage2_warmup_steps, frame_stride=recipe.stage2_frame_stride, seed=recipe.seed,
        mixed_precision=recipe.mixed_precision,
        namer="" if recipe.pose_namer == "vlm" else recipe.pose_namer, text_encoder=recipe.text_encoder,
        pose_labels=recipe.pose_labels, steps_per_chunk=recipe.steps_per_chunk, resume=True, progress=progress,
        save_every=SAVE_EVERY)


def for_policy_type(recipe: Recipe, policy_type: str) -> Recipe:
    """The recipe as a policy type trains it: one that writes no reasoning (action-only, pi0)
    names the pose head's objects from its own VLM states (the classifier, pose namer "vlm")
    where the recipe has the reasoning name them; ECoT names them from the chain it generates.
    The counterfactual pairs are compact samples: only the compact reasoning trains on them."""
    from intentionvla.core.policy_types import get_policy_type

    kind = get_policy_type(policy_type)
    if recipe.pose_namer == "reasoning" and not kind.names_pair:
        recipe = dataclasses.replace(recipe, pose_namer="vlm")
    if kind.reasoning != "compact" and recipe.stage1_counterfactual_pairs:
        recipe = dataclasses.replace(recipe, stage1_counterfactual_pairs=0.0)
    return recipe


def train_recipe(recipe: Recipe, dataset: str | Path, policy: str | Path, stage1: str | Path | None = None, *,
                 policy_type: str = "intentionvla", drop: str = "", train_vlm: bool = False,
                 max_steps: int | None = None, progress: bool = True, announce=None) -> dict[str, float]:
    """Train `recipe` on the annotated `dataset` into `policy` (stage 1 into `stage1`,
    default <policy>-stage1), resumable -> wall seconds of each step trained now or before
    ({"stage1_s", "stage2_s", ...}, kept in <policy>-train.json).
    `announce(prog, cfg)` is called before each stage (make demo prints the command)."""
    from .stage1 import run_stage1
    from .stage2 import run_stage2

    recipe = for_policy_type(recipe, policy_type)
    recipe.validate()
    dataset, policy = Path(dataset), Path(policy)
    stage1 = Path(stage1) if stage1 is not None else beside(policy, "stage1")
    times_file = beside(policy, TIMES_FILE)
    times = read_json(times_file, "train times") if times_file.is_file() else {}

    def stage(key: str, prog: str, cfg, run) -> None:
        if announce is not None:
            announce(prog, cfg)
        start = time.perf_counter()
        result = run(cfg)
        if result.losses:  # trained now (not only re-read): add this run's time
            times[key] = round(times.get(key, 0.0) + time.perf_counter() - start, 1)
        write_json(times_file, times)

    stage("stage1_s", "intentionvla train stage1",
          stage1_config(recipe, dataset, stage1, policy_type, drop, progress), run_stage1)
    stage2 = beside(policy, "stage2") if recipe.refine_localizer else policy
    stage("stage2_s", "intentionvla train stage2",
          stage2_config(recipe, dataset, stage1, stage2, train_vlm, progress), run_stage2)
    if recipe.refine_localizer:
        _refine(recipe, dataset, stage2, policy, times, max_steps, progress)
        write_json(times_file, times)
    return times


def _refine(recipe: Recipe, dataset: Path, policy: Path, out: Path, times: dict[str, float],
            max_steps: int | None, progress: bool) -> None:
    """Roll `policy` out on REFINE_SUITES at seed + 1 (recipe.refine_trials per task and
    suite), then refine its localizer on those frames and the demonstrations (splitting its
    readout if recipe.refine_readout) into `out`; with recipe.ground_scenes, into
    <out>-refined, then grow that head by the grounding scenes' kinds with a text namer
    into `out`. Each step is skipped once done."""
    from intentionvla.eval.pose_frames import (GROUNDING_EVERY, GROUNDING_SEED, collect_grounding_frames,
                                               collect_pose_frames)

    from .pose_head import LocalizerConfig, refine_localizer

    def collect(name: str, key: str, run) -> Path:
        path = beside(out, name)
        if not path.is_file():
            start = time.perf_counter()
            run(path)
            times[key] = round(time.perf_counter() - start, 1)
        return path

    def localizer(key: str, **fields) -> None:
        start = time.perf_counter()
        result = refine_localizer(LocalizerConfig(
            dataset=str(dataset), steps=recipe.refine_steps, warmup_steps=min(100, recipe.refine_steps // 10),
            seed=recipe.seed, resume=True, progress=progress, log_every=50, save_every=SAVE_EVERY, **fields))
        if result.losses:
            times[key] = round(times.get(key, 0.0) + time.perf_counter() - start, 1)

    frames = collect(ROLLOUT_POSES, "collect_poses_s", lambda path: collect_pose_frames(
        policy, list(REFINE_SUITES), recipe.refine_trials, recipe.seed + 1, 2, path,
        steps_per_chunk=recipe.steps_per_chunk, max_steps=max_steps, progress=progress))
    refined = beside(out, "refined") if recipe.ground_scenes else out
    localizer("localizer_s", out=str(refined), policy=str(policy), frames=[str(frames)], readout=recipe.refine_readout)
    if recipe.ground_scenes:
        scenes = collect(GROUNDING_FRAMES, "collect_grounding_s", lambda path: collect_grounding_frames(
            policy, recipe.ground_scenes, GROUNDING_SEED, GROUNDING_EVERY, path, progress=progress))
        localizer("grounding_s", out=str(out), policy=str(refined), frames=[str(frames), str(scenes)],
                  add_objects=True, namer="text", text_encoder=recipe.text_encoder)


@dataclass
class TrainConfig(Recipe):
    """`intentionvla train --config NAME --dataset DS --out DIR`: a named recipe (RECIPES:
    tiny, demo, text-namer, demo-8-layers, reads-scene, sim-best, paper, paper-tiny,
    qwen2.5-vl) on an annotated LeRobot v3.0 dataset; any flag then overrides the recipe.
    Stage 1 into DIR/stage1, the policy into DIR/policy; re-run the same command to resume."""

    dataset: str = ""  # annotated LeRobot v3.0 dataset dir (`intentionvla annotate`; required)
    out: str = ""  # output folder (required)
    policy_type: PolicyTypeName = "intentionvla"  # the policy type: intentionvla or a baseline by the same recipe
    progress: bool = True  # progress bars


def run_train(cfg: TrainConfig) -> dict[str, float]:
    """The `intentionvla train --config` command: check, then train the recipe."""
    if not cfg.dataset or not cfg.out:
        raise ValueError("--dataset and --out are required (intentionvla train --config NAME --dataset DS --out DIR)")
    if not (Path(cfg.dataset) / "meta" / "info.json").is_file():
        raise FileNotFoundError(f"--dataset {cfg.dataset}: no meta/info.json there (a LeRobot v3.0 dataset dir)")
    out = Path(cfg.out)
    return train_recipe(recipe_fields(cfg), cfg.dataset, out / "policy", out / "stage1", policy_type=cfg.policy_type,
                        progress=cfg.progress)
