import dataclasses
import typing

import pytest

from intentionvla.model import PolicyConfig, PoseHeadConfig


def test_round_trip_through_dict():
    cfg = PolicyConfig(policy_type="ecot", num_queries=4, chunk_size=8)
    cfg.backbone.image_max_pixels = 112 * 112
    back = PolicyConfig.from_dict(cfg.to_dict())
    assert back == cfg
    assert back.reasoning_budget == 256


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"policy_type": "rt2"}, "policy_type"),
        ({"num_queries": 0}, "num_queries"),
        ({"diffusion_hidden": 130}, "divisible"),
        ({"prompt_template": "do it"}, "{instruction}"),
        ({"normalization_mode": "quantile"}, "normalization_mode"),
        ({"num_inference_steps": 1000}, "num_inference_steps"),
        ({"bogus": 1}, "unknown policy config keys"),
        ({"pose": {"objects": ["phone", "hand"], "namer": "llm"}}, "pose.namer"),
        ({"pose": {"objects": ["phone", "hand"], "readout": "mean"}}, "pose.readout"),
        ({"pose": {"objects": ["phone"]}}, "pose.objects needs two or more distinct"),
        ({"pose": {"objects": ["phone", "hand"], "bogus": 1}}, r"unknown pose config keys: \['bogus'\]"),
        ({"backbone": {"preset": "qwen2.5-vl"}}, "backbone.path"),
        ({"backbone": {"dtype": "int8"}}, "backbone.dtype"),
        ({"backbone": {"tiny": {"hidden_size": 100}}}, "backbone.tiny needs hidden_size 64 or a multiple of 128"),
        ({"backbone": {"image_max_pixels": 28 * 28}}, "backbone.image_max_pixels must be >= 3136"),
    ],
)
def test_bad_config_is_rejected_with_the_field_named(change, message):
    data = PolicyConfig().to_dict()
    for key, value in change.items():
        if isinstance(value, dict) and data.get(key) is None:  # an optional part the default leaves out
            data[key] = value
        elif isinstance(value, dict):
            for k, v in value.items():
                if isinstance(v, dict):
                    data[key][k].update(v)
                else:
                    data[key][k] = v
        else:
            data[key] = value
    with pytest.raises(ValueError, match=message.replace("{", r"\{").replace("}", r"\}") if "{" in message
                       else message):
        PolicyConfig.from_dict(data)


def _leaf_fields(cls: type) -> list[str]:
    """Every leaf setting of a config dataclass: nested dataclasses (an optional one too) recursed into."""
    hints, leaves = typing.get_type_hints(cls), []
    for f in dataclasses.fields(cls):
        nested = [t for t in (hints[f.name], *typing.get_args(hints[f.name])) if dataclasses.is_dataclass(t)]
        leaves += [f"{f.name}.{leaf}" for leaf in _leaf_fields(nested[0])] if nested else [f.name]
    return leaves


def test_the_policy_config_has_at_most_35_settings():
    leaves = _leaf_fields(type(PolicyConfig()))
    assert "pose.namer" in leaves and "backbone.tiny.hidden_size" in leaves  # the pose head's are counted
    assert len(leaves) <= 35, leaves


def test_the_pose_head_round_trips_nested():
    cfg = PolicyConfig(use_state=True, pose=PoseHeadConfig(objects=["phone", "hand"], namer="reasoning",
                                                           readout="per-object"))
    data = cfg.to_dict()
    assert data["pose"] == {"objects": ["phone", "hand"], "namer": "reasoning", "text_encoder": "",
                            "readout": "per-object"}
    assert PolicyConfig.from_dict(data) == cfg
    assert PolicyConfig.from_dict(PolicyConfig().to_dict()).pose is None  # no head
    with pytest.raises(ValueError, match="reads the pair the policy's reasoning names; a action-only policy decodes none"):
        PolicyConfig(policy_type="action-only", pose=PoseHeadConfig(objects=["phone", "hand"],
                                                                    namer="reasoning")).validate()
    with pytest.raises(ValueError, match="pose head needs state_dim 7"):
        PolicyConfig(state_dim=6, pose=PoseHeadConfig(objects=["phone", "hand"])).validate()


def test_a_config_of_the_old_flat_layout_is_refused_naming_its_keys():
    """The pose head's fields were flat, and some knobs were removed: such a config names them
    all in one error and says to retrain; nothing reads it half-way."""
    data = PolicyConfig().to_dict()
    data.update(object_poses=True, pose_objects=["phone", "hand"], pose_selector="queries", beta_schedule="linear")
    data["backbone"]["attn_implementation"] = "sdpa"
    data["backbone"]["small"]["detail_layer"] = 6
    data["backbone"]["tiny"]["mrope_section"] = [8, 12, 12]
    with pytest.raises(ValueError) as caught:
        PolicyConfig.from_dict(data)
    message = str(caught.value)
    for key in ("object_poses -> pose", "pose_objects -> pose.objects", "pose_selector", "beta_schedule",
                "backbone.attn_implementation", "backbone.small.detail_layer", "backbone.tiny.mrope_section",
                "retrain with this version"):
        assert key in message, (key, message)


def test_the_tiny_backbones_shape_follows_from_its_width_and_depth():
    from intentionvla.model.backbone import mrope_section

    from intentionvla.model.backbone import tiny_shape

    assert mrope_section(64) == [8, 12, 12] and mrope_section(32) == [4, 6, 6]
    for head_dim in (8, 10, 16, 32, 64, 128):
        assert sum(mrope_section(head_dim)) * 2 == head_dim and min(mrope_section(head_dim)) >= 1
    default = tiny_shape(256, 4)  # the default tiny's: 4 heads of 64, 2 KV heads, a 2-block tower of 128
    assert (default["heads"], default["kv_heads"], default["head_dim"], default["intermediate"]) == (4, 2, 64, 512)
    assert (default["vision_depth"], default["vision_hidden"], default["vision_heads"]) == (2, 128, 2)
    small = tiny_shape(64, 2)  # the training tests': 2 heads of 32, 1 KV head, a 1-block tower of 32
    assert (small["heads"], small["kv_heads"], small["head_dim"], small["vision_depth"]) == (2, 1, 32, 1)
    for width in (64, 128, 256, 384, 512):
        shape = tiny_shape(width, 4)
        assert shape["heads"] * shape["head_dim"] == width and shape["heads"] % shape["kv_heads"] == 0
