"""Stage 1: embodied intention reasoning. Cross-entropy on the stage-1 chat turns
(intention / spatial / compact formats, or the ECoT chain), training the VLM in full or
through LoRA adapters (peft). The queries and the action expert are not touched.

    run_stage1(Stage1Config) -> LoopResult      (writes a policy checkpoint to config.out)

The policy's `prompt_template` is set to the prompt of the reasoning the policy decodes
at inference ("{instruction}\\nnext move:" for intentionvla, "...reasoning:" for ecot),
so the inference engine asks exactly what stage 1 taught.
"""
from __future__ import annotations

import copy
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
import torch
from safetensors.torch import load_file, save_file
from torch import nn

from intentionvla.core.policy_types import PolicyTypeName, get_policy_type
from intentionvla.core.run_config import command_line, from_dict, overrides_of, resolved, set_fields, to_argv
from intentionvla.core.schema import CAMERA
from intentionvla.model import IGNORE_INDEX, PolicyConfig, build_policy, load_policy, save_policy
from intentionvla.model.configuration_intentionvla import PRESETS
from intentionvla.model.inputs import check_free_text
from intentionvla.model.presets import load_tokenizer
from intentionvla.model.tokenizer import train_tokenizer

from .checkpointing import TRAIN_STATE_DIR, has_train_state
from .data import FrameSource, SampleOrder, Stage1Dataset, parse_format_weights
from .loop import (
    LoopConfig, LoopResult, begin_run, make_accelerator, one_writer, run_training, seed_everything,
)
from .normalization import dataset_normalizer

PresetName = Literal[PRESETS]  # the generated CLI offers (and checks) these choices
# Stage 1's model settings: every PolicyConfig field, nested as it is, None = the default
# (--model-overrides.backbone.small.lm-layers 8), except those Stage1Config itself owns.
OWN_FIELDS = ("policy_type", "camera", "prompt_template", "backbone.preset", "backbone.path", "backbone.dtype")
PolicyOverrides = overrides_of(PolicyConfig, OWN_FIELDS)
LORA_FILE = "lora.safetensors"
LORA_TARGETS = ("q_proj", "k_proj", "v_proj", "o_proj", "gate_proj", "up_proj", "down_proj")


@dataclass
class Stage1Config(LoopConfig):
    """Stage 1, embodied intention reasoning: cross-entropy on the VLM (docs/training.md)."""

    dataset: str = ""  # annotated LeRobot v3.0 dataset dir (required)
    preset: PresetName = "tiny"  # tiny (random Qwen2.5-VL, tests), small (MobileNetV2 + SmolLM2-135M from their wheels), qwen2.5-vl (--model-path)
    model_path: str | None = None  # local Hugging Face Qwen2.5-VL dir (preset qwen2.5-vl)
    policy_type: PolicyTypeName = "intentionvla"  # the policy type (core.policy_types)
    drop: list[str] = field(default_factory=list)  # formats to leave out (the paper's ablations): intention spatial compact
    format_weights: dict[str, float] = field(default_factory=dict)  # each format's share, e.g. intention 1 compact 2
    # every batch holds one format (drawn by its share), so it pads only to that format's
    # length: a compact batch is ~76 tokens, not the ~125 a mixed batch pads to
    group_formats: bool = False
    # keep the LM's pretrained token embeddings (and the head tied to them) frozen: no
    # gradient for the 28 M-parameter vocabulary matrix, no optimizer state for it
    freeze_embeddings: bool = False
    # extra compact samples, this share of the frames: a frame's instruction on another
    # episode's image, its pair alone as target (annotate.formats.counterfactual_pairs): the
    # pair the reasoning leads with then comes from the words, not from a memorized scene
    counterfactual_pairs: float = 0.0
    lora: bool = False  # train LoRA adapters instead of the whole VLM
    lora_rank: int = 16
    lora_alpha: int = 32
    # the lr of the modules trained beside the LM (the composite's random projector) as a
    # multiple of --lr; LLaVA aligns its new projector at a higher rate than it tunes the LM
    adapter_lr_scale: float = 1.0
    vocab_size: int = 4096  # the tiny preset's tokenizer size
    camera: str = CAMERA  # the dataset camera the policy reads
    dtype: str = "float32"  # backbone weights: float32 | bfloat16
    # PolicyConfig fields to set, nested as PolicyConfig is (--model-overrides.pose.namer vlm adds
    # the pose head, its objects read from the dataset's annotation unless
    # --model-overrides.pose.objects names them; --model-overrides.backbone.small.lm-layers 8;
    # a dict of them in Python); the policy type,
    # camera, preset, model path and dtype are this config's own flags
    model_overrides: PolicyOverrides = field(default_factory=PolicyOverrides)

    def __post_init__(self) -> None:
        if isinstance(self.model_overrides, dict):
            try:
                self.model_overrides = from_dict(PolicyOverrides, self.model_overrides)
            except (TypeError, ValueError) as exc:
                raise ValueError(f"bad model override: {exc}") from None

    def run_config(self) -> dict[str, Any]:
        keep = ("preset", "policy_type", "drop", "format_weights", "lora", "lora_rank", "seed",
                "batch_size", "grad_accum", "vocab_size")
        # set only when they differ from the default, so runs from before them resume
        optional = {"adapter_lr_scale": self.adapter_lr_scale} if self.adapter_lr_scale != 1.0 else {}
        optional.update({k: True for k in ("group_formats", "freeze_embeddings") if getattr(self, k)})
        if self.counterfactual_pairs:
            optional["counterfactual_pairs"] = self.counterfactual_pairs
        return {"stage": 1, **{k: getattr(self, k) for k in keep}, **optional,
                "model_overrides": set_fields(self.model_overrides)}


def model_override_flags(overrides: dict[str, Any]) -> list[str]:
    """A dict of PolicyConfig overrides -> the `train stage1` flags that set them."""
    return to_argv(from_dict(PolicyOverrides, overrides), "model-overrides.")


def policy_config(cfg: Stage1Config) -> PolicyConfig:
    """A fresh PolicyConfig for the run: the defaults, what the overrides set (backbone
    included), and what the run config owns (policy type, its prompt, camera, backbone
    preset, path and dtype); the pose head's objects from the dataset unless set."""
    overrides = set_fields(cfg.model_overrides)
    backbone = {**overrides.pop("backbone", {}), "preset": cfg.preset, "path": cfg.model_path, "dtype": cfg.dtype}
    pose = overrides.get("pose")
    if pose is not None and not pose.get("objects") and cfg.dataset:
        from intentionvla.annotate.formats import pose_objects

        pose["objects"] = pose_objects(cfg.dataset)
    config = from_dict(PolicyConfig, {**overrides, "backbone": backbone, "policy_type": cfg.policy_type,
                                      "prompt_template": get_policy_type(cfg.policy_type).prompt_template,
                                      "camera": cfg.camera})
    config.validate()
    return config


def needs_own_tokenizer(config: PolicyConfig) -> bool:
    """A random-init backbone reads the project's tokenizer (trained on the data's text)."""
    b = config.backbone
    return b.preset == "tiny" or (b.preset == "small" and not b.small.pretrained)


def build_initial_policy(cfg: Stage1Config, texts: list[str], tokenizer=None):
    """The stage-0 policy: tiny (seeded random init, tokenizer trained on `texts`) or the
    pretrained Qwen2.5-VL at `cfg.model_path`."""
    config = policy_config(cfg)
    if tokenizer is None and needs_own_tokenizer(config):
        tokenizer = train_tokenizer(texts, cfg.vocab_size)
    torch.manual_seed(cfg.seed)
    return build_policy(config, tokenizer)


# ---------------------------------------------------------------------------- LoRA


def add_lora(policy, rank: int, alpha: int) -> None:
    """Inject LoRA adapters into the language model's linear layers (in place)."""
    from peft import LoraConfig, inject_adapter_in_model

    lm = policy.backbone.language_model
    inject_adapter_in_model(LoraConfig(r=rank, lora_alpha=alpha, target_modules=list(LORA_TARGETS)), lm)


def lora_state(policy) -> dict[str, torch.Tensor]:
    return {n: p.detach().cpu().contiguous() for n, p in policy.named_parameters() if "lora_" in n}


def merged_copy(policy):
    """A copy of `policy` with every LoRA layer merged into its base layer (for saving)."""
    merged = copy.deepcopy(policy)
    for name, module in list(merged.named_modules()):
        if hasattr(module, "base_layer") and hasattr(module, "merge"):
            module.merge()
            parent_name, _, child = name.rpartition(".")
            setattr(merged.get_submodule(parent_name), child, module.get_base_layer())
    return merged


# ----------------------------------------------------------------------- objective


class LMObjective(nn.Module):
    """forward(batch) -> mean next-token cross-entropy on the target tokens."""

    def __init__(self, policy):
        super().__init__()
        self.policy = policy

    def forward(self, batch: dict[str, torch.Tensor]) -> torch.Tensor:
        return self.policy.lm_loss(batch)

    @staticmethod
    def loss_weight(batch: dict[str, torch.Tensor]) -> int:
        """Elements the loss averages over: predicted target tokens."""
        return int((batch["labels"][:, 1:] != IGNORE_INDEX).sum())


def trainable_params(policy, lora: bool, freeze_embeddings: bool = False) -> list[tuple[str, nn.Parameter]]:
    """Freeze everything, then unfreeze the backbone (or only its LoRA adapters and the
    modules trained beside them, e.g. the composite's projector); frozen parts stay frozen,
    and so do the token embeddings with `freeze_embeddings`."""
    policy.requires_grad_(False)
    backbone = policy.backbone
    for name, p in backbone.named_parameters():
        if name.startswith(backbone.frozen_prefixes):
            continue
        p.requires_grad_(("lora_" in name or name.startswith(backbone.adapter_prefixes)) if lora else True)
    if freeze_embeddings:
        backbone.token_embeddings.weight.requires_grad_(False)
    return [(n, p) for n, p in policy.named_parameters() if p.requires_grad]


def adapter_lr_scales(policy, scale: float) -> dict[str, float]:
    """The loop's lr scales for --adapter-lr-scale: the backbone's adapter modules."""
    if scale == 1.0:
        return {}
    prefixes = policy.backbone.adapter_prefixes
    if not prefixes:
        raise ValueError(f"--adapter-lr-scale: the {policy.backbone.family} backbone trains no adapter "
                         "beside its LM (its projector is pretrained); leave it at 1")
    return {f"backbone.{prefix}": scale for prefix in prefixes}


def reasoning_objects(dataset_root: str | Path) -> list[str]:
    """The checkpoint's object vocabulary (sorted): the objects the dataset's compact
    reasoning names and those its info.json declares an instruction may name (a simulator
    recording declares its whole catalog, so novel objects and the hand can be named). The
    engine decodes under it, in eval and on the server alike."""
    from intentionvla.annotate.formats import reasoning_for
    from intentionvla.core.atomic import read_json
    from intentionvla.core.grammar import compact_object, humanize, named_pair, pair_phrase
    from intentionvla.core.schema import declared_objects

    texts = reasoning_for(dataset_root, "compact").values()
    named = {compact_object(pair_phrase(text)) for text in texts} | {n for t in texts for n in named_pair(t) or ()}
    declared = declared_objects(read_json(Path(dataset_root) / "meta" / "info.json", "dataset info"))
    return sorted(named | {humanize(name) for name in declared})


def reasoning_vocabulary(tokenizer, targets) -> list[int]:
    """The sorted token ids of the reasoning texts a policy without a grammar (ECoT) is
    trained to write: the engine's free decoding picks among them (InferenceEngine)."""
    return sorted({i for text in set(targets) for i in tokenizer(text, add_special_tokens=False)["input_ids"]})


# ----------------------------------------------------------------------------- run


@one_writer
def run_stage1(cfg: Stage1Config, dataset: Stage1Dataset | None = None, accelerator=None) -> LoopResult:
    """Train stage 1 and write the checkpoint to `cfg.out`. `dataset` overrides reading
    `cfg.dataset` (tests, in-memory data)."""
    get_policy_type(cfg.policy_type)  # a clear error for an unknown one
    if cfg.preset not in PRESETS:
        raise ValueError(f"--preset must be one of {', '.join(PRESETS)}, got {cfg.preset!r}")
    if cfg.preset == "qwen2.5-vl" and not cfg.model_path:
        raise ValueError("--preset qwen2.5-vl needs --model-path (a local Hugging Face checkpoint dir)")
    weights = parse_format_weights(cfg.format_weights)
    run_config, done = begin_run(cfg, cfg.run_config(), dataset=cfg.dataset)
    if done is not None:
        return done
    if dataset is None:
        if not cfg.dataset:
            raise ValueError("--dataset is required")
        dataset = Stage1Dataset.from_dataset(cfg.dataset, cfg.policy_type, cfg.drop, weights, cfg.camera,
                                             cfg.counterfactual_pairs, cfg.seed)
    accelerator = accelerator or make_accelerator(cfg.mixed_precision)
    out = Path(cfg.out)

    resuming = cfg.resume and has_train_state(out)
    if resuming and not cfg.lora:
        policy = load_policy(out, device=accelerator.device).policy
        normalizer = load_policy_normalizer(out)
    else:
        tokenizer = load_tokenizer(out) if resuming and needs_own_tokenizer(policy_config(cfg)) else None
        policy = build_initial_policy(cfg, dataset.texts(), tokenizer).to(accelerator.device)
        normalizer = dataset_normalizer(cfg.dataset, policy.config) if cfg.dataset else None
        if normalizer is None:
            normalizer = _frames_normalizer(dataset.frames, policy.config)
        if cfg.lora:
            seed_everything(cfg.seed)
            add_lora(policy, cfg.lora_rank, cfg.lora_alpha)
            if resuming:
                _load_lora(policy, out / TRAIN_STATE_DIR / LORA_FILE)
    for text in set(dataset.texts()):  # a special token in the data fails now, not mid-run
        check_free_text(policy.processor.tokenizer, text)
    named = trainable_params(policy, cfg.lora, cfg.freeze_embeddings)
    lr_scales = adapter_lr_scales(policy, cfg.adapter_lr_scale)

    def make_batch(indices: np.ndarray) -> dict[str, torch.Tensor]:
        examples = [dataset[int(i)] for i in indices]
        return policy.build_lm_batch([x.image for x in examples], [x.prompt for x in examples],
                                     [x.target for x in examples], [x.open_ended for x in examples])

    # The objects the compact reasoning names: the engine decodes under this grammar; a
    # reasoning without one (ECoT) is decoded among the tokens of its training texts.
    kind = get_policy_type(cfg.policy_type)
    decoding = {}
    if kind.grammar and cfg.dataset:
        # "paired": trained on the compact reasoning led by its pair (core.grammar.paired_text)
        decoding = {"reasoning_objects": reasoning_objects(cfg.dataset), "reasoning_grammar": "paired"}
    elif kind.uses_reasoning and not kind.grammar:
        targets = [s.target for s in dataset.samples]
        decoding = {"reasoning_vocabulary": reasoning_vocabulary(policy.tokenizer, targets)}

    def save_checkpoint(path: Path, write_extra) -> None:
        to_save = merged_copy(policy) if cfg.lora else policy

        def extra(tmp: Path) -> None:
            write_extra(tmp)
            if cfg.lora:
                save_file(lora_state(policy), str(tmp / TRAIN_STATE_DIR / LORA_FILE))

        save_policy(to_save, path, normalizer, {"stage": 1, "train": _jsonable(resolved(cfg)),
                                                "command": command_line("intentionvla train stage1", cfg), **decoding},
                    extra)

    policy.train()
    return run_training(
        config=cfg, objective=LMObjective(policy), named_params=named, lr_scales=lr_scales,
        order=(dataset.format_batches(cfg.batch_size, cfg.seed) if cfg.group_formats
               else SampleOrder(len(dataset), cfg.seed, dataset.sample_weights())),
        make_batch=make_batch, save_checkpoint=save_checkpoint,
        run_config=run_config, accelerator=accelerator,
    )


def load_policy_normalizer(path: Path):
    from intentionvla.model.normalization import Normalizer

    return Normalizer.load(path / "normalization.json")


def _frames_normalizer(frames: FrameSource, config: PolicyConfig):
    from .normalization import normalizer_from_arrays

    actions = np.concatenate([frames.actions(e) for e in frames.episodes()])
    states = None
    if hasattr(frames, "states"):
        try:
            states = np.concatenate([frames.states(e) for e in frames.episodes()])
        except ValueError:
            states = None
    return normalizer_from_arrays(actions, states, config.normalization_mode)


def _load_lora(policy, file: Path) -> None:
    if not file.is_file():
        raise FileNotFoundError(f"cannot resume a LoRA run: {file} is missing")
    state = load_file(str(file))
    params = dict(policy.named_parameters())
    missing = sorted(set(n for n in params if "lora_" in n) - set(state))
    if missing or set(state) - set(params):
        raise ValueError(f"{file} does not match the LoRA layout of this run (missing {missing[:3]}); "
                         f"was --lora-rank changed?")
    with torch.no_grad():
        for name, value in state.items():
            params[name].copy_(value)


def _jsonable(d: dict) -> dict:
    return {k: v for k, v in d.items() if isinstance(v, (str, int, float, bool, list, dict, type(None)))}
