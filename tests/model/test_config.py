import pytest

from intentionvla.model import PolicyConfig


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
        ({"pose_selector": "reasoning"}, "pose_selector"),
        ({"backbone": {"preset": "qwen2.5-vl"}}, "backbone.path"),
        ({"backbone": {"dtype": "int8"}}, "backbone.dtype"),
        ({"backbone": {"tiny": {"mrope_section": [8, 8, 8]}}}, "mrope_section"),
    ],
)
def test_bad_config_is_rejected_with_the_field_named(change, message):
    data = PolicyConfig().to_dict()
    for key, value in change.items():
        if isinstance(value, dict):
            for k, v in value.items():
                if isinstance(v, dict):
                    data[key][k].update(v)
                else:
                    data[key][k] = v
        else:
            data[key] = value
    with pytest.raises(ValueError, match=message.replace("{", r"\{").replace("}", r"\}")):
        PolicyConfig.from_dict(data)


def test_an_object_poses_config_saved_before_pose_selector_reads_the_query_states():
    """Checkpoints of the object_poses head from before the field named the objects from the
    query states: loading one keeps that, a new config defaults to the prompt's state."""
    data = PolicyConfig(object_poses=True, pose_objects=["phone", "hand"]).to_dict()
    assert PolicyConfig.from_dict(data).pose_selector == "prompt-mean"
    del data["pose_selector"]
    assert PolicyConfig.from_dict(data).pose_selector == "queries"
