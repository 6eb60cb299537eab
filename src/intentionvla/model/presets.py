"""Presets: build a fresh policy from a config ("tiny", "small" or a local "qwen2.5-vl" dir).

    build_policy(config, tokenizer=None) -> IntentionVLAPolicy
    build_tiny_policy(policy_type, texts, vocab_size=1024, seed=0, **overrides)
"""
from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path
from typing import Any

import torch
from transformers import AutoTokenizer, PreTrainedTokenizerBase

from .backbone import build_tiny_backbone, load_hf_backbone
from .configuration_intentionvla import IMAGE_MIN_PIXELS, BackboneConfig, PolicyConfig
from .modeling_intentionvla import IntentionVLAPolicy
from .processor import ImageOnlyQwenProcessor, build_image_processor
from .tokenizer import train_tokenizer


def build_processor(config: BackboneConfig, tokenizer: PreTrainedTokenizerBase):
    """The backbone family's processor (tokenizer + image preprocessing)."""
    if config.family == "composite":
        from .composite import CompositeProcessor, add_vision_tokens

        return CompositeProcessor(add_vision_tokens(tokenizer), config.small.image_size, config.small.image_grid)
    return ImageOnlyQwenProcessor(build_image_processor(IMAGE_MIN_PIXELS, config.image_max_pixels), tokenizer)


def load_tokenizer(path: str | Path) -> PreTrainedTokenizerBase:
    path = Path(path)
    if not (path / "tokenizer.json").is_file() and not (path / "tokenizer_config.json").is_file():
        raise FileNotFoundError(f"no tokenizer files (tokenizer.json / tokenizer_config.json) in {path}")
    return AutoTokenizer.from_pretrained(str(path), local_files_only=True)


def build_policy(config: PolicyConfig, tokenizer: PreTrainedTokenizerBase | None = None,
                 device: str | torch.device = "cpu") -> IntentionVLAPolicy:
    """A new policy: random tiny backbone (needs `tokenizer`), the small composite
    (pretrained parts from their wheels; a random one of `backbone.small`'s size needs
    `tokenizer`) or pretrained Qwen2.5-VL weights from `config.backbone.path` (tokenizer
    read from there unless given). The queries and the action expert are freshly initialized."""
    config.validate()
    bcfg = config.backbone
    if bcfg.preset == "small":
        from .composite import build_composite_backbone

        backbone, tokenizer = build_composite_backbone(bcfg, tokenizer)
    elif bcfg.preset == "tiny":
        if tokenizer is None:
            raise ValueError("the tiny preset needs a tokenizer: use train_tokenizer(texts) or build_tiny_policy")
        backbone = build_tiny_backbone(bcfg, tokenizer)
    else:
        path = Path(bcfg.path)
        if not path.is_dir():
            raise FileNotFoundError(f"backbone.path is not a directory: {path}")
        tokenizer = tokenizer or load_tokenizer(path)
        backbone = load_hf_backbone(str(path), bcfg.dtype, device)
    policy = IntentionVLAPolicy(config, backbone, build_processor(bcfg, tokenizer))
    if policy.object_poses is not None:  # its frozen trunk is ImageNet's (the MobileNetV2 wheel)
        from .vision import pretrained_mobilenet_v2

        policy.object_poses.load_trunk(pretrained_mobilenet_v2())
    return policy.to(device)


def build_tiny_policy(policy_type: str = "intentionvla", texts: Iterable[str] = (), vocab_size: int = 1024,
                      seed: int = 0, device: str | torch.device = "cpu", **overrides: Any) -> IntentionVLAPolicy:
    """Random-init tiny policy with a BPE tokenizer trained on `texts` (seconds on CPU).

    `overrides` set PolicyConfig fields (e.g. chunk_size=8, use_state=True)."""
    texts = list(texts) or ["move forward to the object", "pick up the phone and hand it to me"]
    tokenizer = train_tokenizer(texts, vocab_size)
    config = PolicyConfig(policy_type=policy_type, **overrides)
    torch.manual_seed(seed)
    return build_policy(config, tokenizer, device)
