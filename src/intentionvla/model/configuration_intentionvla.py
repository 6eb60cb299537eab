"""Typed configuration of the IntentionVLA policy and its backbone (JSON round trip).

`PolicyConfig.to_dict()` is what `config.json` stores under "policy"; `from_dict` rejects
unknown keys and bad values with a message naming the field.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

from intentionvla.core.policy_types import POLICY_TYPES, PolicyType, get_policy_type
from intentionvla.core.prompts import INSTRUCTION_ONLY, check_template
from intentionvla.core.schema import ACTION_DIM, CAMERA, IMAGE_SIZE, STATE_DIM

from .action_space import ACTION_SPACES
from .object_poses.config import PoseHeadConfig
PRESETS = ("tiny", "small", "qwen2.5-vl")
DTYPES = ("float32", "bfloat16", "float16")
NORMALIZATION_MODES = ("min_max", "mean_std")
@dataclass
class TinyBackboneSpec:
    """Size of the random-init `tiny` Qwen2.5-VL (~6 M parameters at vocab 4096); the rest of
    its architecture follows from these (model.backbone.tiny_shape)."""

    hidden_size: int = 256  # the LM's width: 64 or a multiple of 128 (heads of 64, KV heads in pairs)
    num_layers: int = 4  # the LM's decoder layers


@dataclass
class SmallBackboneSpec:
    """The `small` composite backbone (model.composite): pretrained MobileNetV2 +
    SmolLM2-135M-Instruct from their wheels, or (pretrained=False, tests) a random small
    Llama (model.composite.RANDOM_LM) with the project's tokenizer and a random MobileNetV2."""

    pretrained: bool = True  # the wheels' weights (False: random, for tests)
    image_size: int = IMAGE_SIZE  # the CNN's input side (px)
    image_grid: int = 7  # image tokens per side (the stride-32 map average-pooled to this)
    lm_layers: int = 0  # pretrained LM only: keep its first N decoder layers (0: all of SmolLM2's 30)


# Qwen2.5-VL's image processor: the fewest pixels an image is resized to.
IMAGE_MIN_PIXELS = 56 * 56


# The small preset's LM depth on this 2-core CPU (the demo's and the ladder's default): SmolLM2's
# first 8 of 30 layers, a stage-1 step 2.9 s instead of 8.3 s.
CPU_LM_LAYERS = 8


def lm_layers_override(preset: str, lm_layers: int) -> dict[str, Any]:
    """The PolicyConfig override (stage 1's model_overrides, as a dict) keeping the small preset's first
    `lm_layers` LM layers; other presets have no such choice, so none."""
    return {"backbone": {"small": {"lm_layers": lm_layers}}} if preset == "small" else {}


@dataclass
class BackboneConfig:
    """Which vision-language backbone to use and how to feed it images.

    preset "tiny": a Qwen2.5-VL built from `tiny` with random weights and the project's own tokenizer.
    preset "small": the composite CNN + SmolLM2 of `small` (pretrained weights from PyPI wheels).
    preset "qwen2.5-vl": `path` is a local Hugging Face checkpoint directory (3B/7B).
    """

    preset: str = "tiny"  # tiny | small | qwen2.5-vl
    path: str | None = None  # qwen2.5-vl: a local Hugging Face checkpoint directory
    dtype: str = "float32"  # the backbone's weights: float32 | bfloat16 | float16
    image_max_pixels: int = 168 * 168  # 224x224 -> 168x168 -> 6x6 = 36 vision tokens
    tiny: TinyBackboneSpec = field(default_factory=TinyBackboneSpec)
    small: SmallBackboneSpec = field(default_factory=SmallBackboneSpec)

    @property
    def family(self) -> str:
        """The backbone family: "composite" (small) or "qwen2.5-vl" (tiny, qwen2.5-vl)."""
        return "composite" if self.preset == "small" else "qwen2.5-vl"

    def validate(self) -> None:
        _check_choice("backbone.preset", self.preset, PRESETS)
        _check_choice("backbone.dtype", self.dtype, DTYPES)
        if self.preset == "qwen2.5-vl" and not self.path:
            raise ValueError("backbone.path is required for preset 'qwen2.5-vl' (a local HF checkpoint dir)")
        if not IMAGE_MIN_PIXELS <= self.image_max_pixels:
            raise ValueError(f"backbone.image_max_pixels must be >= {IMAGE_MIN_PIXELS} (the image processor's "
                             f"fewest pixels), got {self.image_max_pixels}")
        small = self.small
        if small.image_size < 32 or not 1 <= small.image_grid <= small.image_size // 32:
            raise ValueError(f"backbone.small needs image_size >= 32 and 1 <= image_grid <= image_size/32, got "
                             f"{small.image_size}, {small.image_grid}")
        if small.lm_layers < 0:
            raise ValueError(f"backbone.small.lm_layers must be >= 0 (0: all layers), got {small.lm_layers}")
        spec = self.tiny
        if not (spec.hidden_size == 64 or spec.hidden_size > 0 and spec.hidden_size % 128 == 0) or spec.num_layers < 1:
            raise ValueError(f"backbone.tiny needs hidden_size 64 or a multiple of 128 (heads of 64 in KV pairs) "
                             f"and num_layers >= 1, got {spec.hidden_size}, {spec.num_layers}")


@dataclass
class PolicyConfig:
    """The action path on top of the backbone (paper: queries -> connector -> DiT -> MLP)."""

    policy_type: str = "intentionvla"  # the policy type (core.policy_types)
    backbone: BackboneConfig = field(default_factory=BackboneConfig)
    num_queries: int = 8  # learnable queries appended after [image; instruction; reasoning]
    chunk_size: int = 16  # actions per predicted chunk
    action_dim: int = ACTION_DIM  # width of an action (7: x y z roll pitch yaw gripper)
    # What a chunk step means (model.action_space): "delta", the paper's per-step pose
    # changes, or "relative", targets relative to the observation the chunk came from.
    action_space: str = "delta"
    state_dim: int = STATE_DIM  # width of the robot state
    use_state: bool = False  # add a proprioceptive state token to the DiT condition
    # Not in the paper (docs/training.md): the object-pose head (PoseHeadConfig; None: none).
    # The objects the policy names, located in a frozen early CNN map by a head trained on
    # the recorded poses (model.object_poses.localizer.GroundedPoses), go to the DiT as pose tokens beside
    # the connector's. Needs the robot state at inference and observation.environment_state
    # + camera calibration in training.
    pose: PoseHeadConfig | None = None
    # Width of the connector (D -> D_diff, 4 transformer layers) and the DiT denoiser (the
    # pi0 expert's too: its layers and heads are the VLM's, model.pi0_expert). The
    # default keeps the action expert smaller than the tiny backbone (1.7 M vs 3.4 M
    # parameters), as the paper's is next to its 7B VLM; at paper scale use a DiT-B-sized
    # expert: --model-overrides.diffusion-hidden 768 --model-overrides.dit-layers 12
    # --model-overrides.num-heads 12.
    diffusion_hidden: int = 128
    connector_layers: int = 4  # transformer layers of the connector
    dit_layers: int = 4  # transformer layers of the DiT
    num_heads: int = 4  # attention heads of the connector and the DiT
    num_train_timesteps: int = 100  # DDPM noise levels in training (diffusers)
    num_inference_steps: int = 10  # DDIM steps at inference
    # Scale of the Gaussian noise DDIM (pi0: its Euler steps) starts from: 1 samples the
    # learned distribution; 0 starts from its centre, a deterministic chunk near the
    # demonstrations' mean (more precise where they are unimodal: on the scripted expert's
    # demonstrations it cut the first step's position error from 2.8 to 2.0 mm).
    ddim_init_noise: float = 1.0
    prompt_template: str = INSTRUCTION_ONLY  # the action path's user turn (stage 1 sets the policy type's)
    max_reasoning_tokens: int | None = None  # greedy reasoning budget; None: the policy type's (core.policy_types)
    # Optional: decoding is constrained to these phrases (e.g. infer.constrained.compact_phrases).
    reasoning_choices: list[str] | None = None
    normalization_mode: str = "min_max"  # how actions are normalized: min_max | mean_std
    # The executed gripper command snapped to closed (0) / open (1), the demonstrations' two
    # values: a half-denoised 0.5 would leave the fingers half shut.
    binary_gripper: bool = True
    image_shape: list[int] = field(default_factory=lambda: [IMAGE_SIZE, IMAGE_SIZE, 3])  # nominal input (H, W, C)
    camera: str = CAMERA  # the camera it was trained on and reads (eval and serve alike)

    def __post_init__(self) -> None:
        if isinstance(self.pose, dict):  # a saved or overridden config's pose head, as a mapping
            self.pose = PoseHeadConfig(**_known(PoseHeadConfig, self.pose, "pose"))

    @property
    def kind(self) -> PolicyType:
        """The policy type's registry entry (core.policy_types)."""
        return get_policy_type(self.policy_type)

    @property
    def reasoning_budget(self) -> int:
        return self.kind.max_reasoning_tokens if self.max_reasoning_tokens is None else self.max_reasoning_tokens

    @property
    def uses_reasoning(self) -> bool:
        return self.kind.uses_reasoning

    def validate(self) -> None:
        _check_choice("policy_type", self.policy_type, POLICY_TYPES)
        _check_choice("normalization_mode", self.normalization_mode, NORMALIZATION_MODES)
        _check_choice("action_space", self.action_space, ACTION_SPACES)
        if self.pose is not None:
            self.pose.validate()
            if self.pose.namer == "reasoning" and not self.kind.names_pair:
                raise ValueError(f"pose.namer 'reasoning' reads the pair the policy's reasoning names; a "
                                 f"{self.policy_type} policy decodes none")
            if self.state_dim != STATE_DIM or self.image_shape[0] != self.image_shape[1] or self.image_shape[0] % 8:
                raise ValueError(f"the pose head needs state_dim {STATE_DIM} (the end-effector pose) and a square "
                                 f"image_shape whose side is a multiple of 8, got state_dim {self.state_dim}, "
                                 f"image_shape {self.image_shape}")
        for name in ("num_queries", "chunk_size", "action_dim", "state_dim", "diffusion_hidden",
                     "connector_layers", "dit_layers", "num_heads", "num_train_timesteps",
                     "num_inference_steps"):
            if int(getattr(self, name)) <= 0:
                raise ValueError(f"{name} must be a positive integer, got {getattr(self, name)!r}")
        if self.diffusion_hidden % self.num_heads:
            raise ValueError(
                f"diffusion_hidden ({self.diffusion_hidden}) must be divisible by num_heads ({self.num_heads})"
            )
        if not (0.0 <= float(self.ddim_init_noise) <= 1.0):
            raise ValueError(f"ddim_init_noise must be in [0, 1], got {self.ddim_init_noise!r}")
        if self.num_inference_steps > self.num_train_timesteps:
            raise ValueError("num_inference_steps must be <= num_train_timesteps")
        check_template(self.prompt_template)
        if self.max_reasoning_tokens is not None and self.max_reasoning_tokens < 0:
            raise ValueError("max_reasoning_tokens must be >= 0")
        self.backbone.validate()

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> PolicyConfig:
        _refuse_old_layout(data)
        data = dict(data)
        backbone = dict(data.pop("backbone", {}))
        tiny = TinyBackboneSpec(**_known(TinyBackboneSpec, backbone.pop("tiny", {}), "backbone.tiny"))
        small = SmallBackboneSpec(**_known(SmallBackboneSpec, backbone.pop("small", {}), "backbone.small"))
        config = cls(
            backbone=BackboneConfig(tiny=tiny, small=small, **_known(BackboneConfig, backbone, "backbone")),
            **_known(cls, data, "policy"),
        )
        config.validate()
        return config


# Keys of configs saved before the pose head's fields were nested and the unhelpful knobs went:
# where each moved (or None: removed, its value now fixed in code).
_OLD_POLICY_KEYS = {"object_poses": "pose", "pose_objects": "pose.objects", "pose_namer": "pose.namer",
                    "pose_text_encoder": "pose.text_encoder", "pose_readout": "pose.readout",
                    "pose_selector": None, "pose_text_dim": None, "beta_schedule": None, "mlp_ratio": None,
                    "dropout": None}
_OLD_BACKBONE_KEYS = ("attn_implementation", "image_min_pixels")
_OLD_TINY_KEYS = ("intermediate_size", "num_heads", "num_kv_heads", "mrope_section", "vision_depth",
                  "vision_hidden_size", "vision_intermediate_size", "vision_heads", "fullatt_block_indexes",
                  "rope_theta")
_OLD_SMALL_KEYS = ("detail_layer", "cell_coords", "hidden_size", "intermediate_size", "num_layers", "num_heads",
                   "num_kv_heads")


def _refuse_old_layout(data: dict[str, Any]) -> None:
    """One ValueError naming every key of the old flat layout in `data` (a saved "policy" dict)."""
    backbone = data.get("backbone") or {}
    moved = [f"{k} -> {data_k}" for k, data_k in _OLD_POLICY_KEYS.items() if k in data and data_k]
    removed = [k for k, to in _OLD_POLICY_KEYS.items() if k in data and not to]
    removed += [f"backbone.{k}" for k in _OLD_BACKBONE_KEYS if k in backbone]
    for spec, keys in (("tiny", _OLD_TINY_KEYS), ("small", _OLD_SMALL_KEYS)):
        removed += [f"backbone.{spec}.{k}" for k in keys if k in (backbone.get(spec) or {})]
    if moved or removed:
        raise ValueError(f"this policy config was saved by an earlier version of intentionvla (moved: {moved}; "
                         f"removed: {removed}): retrain with this version")


def _check_choice(name: str, value: Any, choices: tuple[str, ...]) -> None:
    if value not in choices:
        raise ValueError(f"{name} must be one of {list(choices)}, got {value!r}")


def _known(cls: type, data: dict[str, Any], where: str) -> dict[str, Any]:
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - names)
    if unknown:
        raise ValueError(f"unknown {where} config keys: {unknown}")
    return data
