"""IntentionVLA model: VLM backbones (Qwen2.5-VL, composite CNN + Llama), learnable queries, connector, DiT.

LeRobot-style split: `configuration_intentionvla` (typed config),
`modeling_intentionvla` (the nn.Module), `processor`/`tokenizer`/`inputs` (processing),
`checkpoint` (save/load), `presets` (build tiny / small / Qwen2.5-VL policies).
"""
from .checkpoint import LoadedPolicy, default_action_stats, load_policy, read_config, save_policy, save_tiny_checkpoint
from .configuration_intentionvla import POLICY_TYPES, BackboneConfig, PolicyConfig, SmallBackboneSpec, TinyBackboneSpec
from .inputs import IGNORE_INDEX
from .modeling_intentionvla import IntentionVLAPolicy
from .normalization import FeatureStats, Normalizer
from .presets import build_policy, build_tiny_policy
from .tokenizer import train_tokenizer

__all__ = [
    "POLICY_TYPES", "BackboneConfig", "PolicyConfig", "SmallBackboneSpec", "TinyBackboneSpec", "IntentionVLAPolicy",
    "FeatureStats", "Normalizer", "LoadedPolicy", "save_policy", "load_policy", "read_config",
    "build_policy", "build_tiny_policy", "train_tokenizer", "IGNORE_INDEX", "default_action_stats",
    "save_tiny_checkpoint",
]
