"""IntentionVLA model: VLM backbones (Qwen2.5-VL, composite CNN + Llama), learnable queries, connector, DiT.

LeRobot-style split: `configuration_intentionvla` (typed config),
`modeling_intentionvla` (the nn.Module), `processor`/`tokenizer`/`inputs` (processing),
`checkpoint` (save/load), `presets` (build tiny / small / Qwen2.5-VL policies);
`object_poses/` the object-pose head (its config, layout, localizer and text namer).
"""
from intentionvla.core.lazy import lazy_exports

_EXPORTS = {
    **dict.fromkeys(("LoadedPolicy", "default_action_stats", "load_policy", "read_config", "save_policy",
                     "save_tiny_checkpoint"), "checkpoint"),
    **dict.fromkeys(("POLICY_TYPES", "BackboneConfig", "PolicyConfig", "SmallBackboneSpec", "TinyBackboneSpec"),
                    "configuration_intentionvla"),
    "PoseHeadConfig": "object_poses.config", "GroundedPoses": "object_poses.localizer",
    "IGNORE_INDEX": "inputs", "IntentionVLAPolicy": "modeling_intentionvla",
    "FeatureStats": "normalization", "Normalizer": "normalization",
    "build_policy": "presets", "build_tiny_policy": "presets", "train_tokenizer": "tokenizer",
}
__all__ = list(_EXPORTS)
# imported on first use: a light submodule (model.action_space, a config) loads without transformers
__getattr__ = lazy_exports(__name__, _EXPORTS)
