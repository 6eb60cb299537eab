"""Observation validation and the action safety gate."""
import numpy as np
import pytest

from intentionvla.serve.safety import SafetyLimits, UnsafeActionError, make_safe
from intentionvla.serve.schema import ObservationSchema, SchemaError, default_observation_schema

SCHEMA = default_observation_schema()


def obs(**override):
    base = {"image": np.zeros((8, 8, 3), np.uint8), "instruction": "pick the cup",
            "state": np.array([0.3, 0, 0.2, 0, 0, 0, 1], np.float64)}
    base.update(override)
    return {k: v for k, v in base.items() if v is not None}


def test_valid_observation_is_cast_to_float32_state():
    out = SCHEMA.validate(obs())
    assert out["state"].dtype == np.float32 and out["instruction"] == "pick the cup"
    assert "state" not in SCHEMA.validate(obs(state=None))  # state is optional


@pytest.mark.parametrize("override, words", [
    ({"imgae": np.zeros(3)}, r"unknown observation key\(s\) \['imgae'\]"),
    ({"image": None}, "missing required observation key 'image'"),
    ({"image": np.zeros((8, 8, 3), np.float32)}, "'image' has dtype float32"),
    ({"image": np.zeros((8, 8, 4), np.uint8)}, r"'image' has shape \(8, 8, 4\); expected \('\*', '\*', 3\)"),
    ({"image": [[0, 0, 0]]}, "'image' must be a numpy array, got list"),
    ({"instruction": 5}, "'instruction' must be a string"),
    ({"instruction": "x" * 5000}, "over the limit of 1024"),
    ({"state": np.array([0, 0, np.nan, 0, 0, 0, 1], np.float32)}, "'state' contains NaN or Inf"),
    ({"state": np.array([0, 0, np.inf, 0, 0, 0, 1], np.float32)}, "NaN or Inf"),
    ({"state": np.array([0, 0, 0, 0, 0, 0, 1.5], np.float32)}, r"'state'\[6\] = .* above the allowed 1.0"),
    ({"state": np.zeros(6, np.float32)}, "'state' has shape"),
    ({"state": np.zeros(7, np.int64)}, "'state' has dtype int64"),
])
def test_bad_observations_name_the_problem(override, words):
    with pytest.raises(SchemaError, match=words):
        SCHEMA.validate(obs(**override))


def test_schema_from_json_form_and_back():
    declared = {"image": {"dtype": "uint8", "shape": [224, 224, 3]},
                "instruction": {"dtype": "str", "max_len": 64},
                "state": {"dtype": ["float32"], "shape": [7], "low": -1, "high": 1, "required": False}}
    schema = ObservationSchema.from_obj(declared)
    with pytest.raises(SchemaError, match="expected"):
        schema.validate(obs())  # 8x8 image, schema wants 224x224
    good = obs(image=np.zeros((224, 224, 3), np.uint8), state=np.zeros(7, np.float32))
    assert set(schema.validate(good)) == {"image", "instruction", "state"}
    assert ObservationSchema.from_obj(schema.to_json()).to_json() == schema.to_json()


LIMITS = SafetyLimits(max_delta_pos=0.05, max_delta_rot=0.1, workspace_low=(0, -0.5, 0.0),
                      workspace_high=(0.5, 0.5, 0.5))
STATE = np.array([0.45, 0.0, 0.25, 0, 0, 0, 1], np.float32)


def test_non_finite_actions_are_refused():
    for bad in (np.nan, np.inf, -np.inf):
        actions = np.zeros((4, 7), np.float32)
        actions[2, 1] = bad
        with pytest.raises(UnsafeActionError, match="non-finite"):
            make_safe(actions, STATE, LIMITS)
    with pytest.raises(UnsafeActionError, match="shape"):
        make_safe(np.zeros((4, 6), np.float32), STATE, LIMITS)


def test_deltas_gripper_and_workspace_are_clamped():
    actions = np.array([[0.04, 0.2, -0.3, 1.0, -1.0, 0.05, 1.7]] * 5, np.float32)  # pushes +x
    safe, report = make_safe(actions, STATE, LIMITS)
    assert np.abs(safe[:, :3]).max() <= 0.05 + 1e-7 and np.abs(safe[:, 3:6]).max() <= 0.1 + 1e-7
    assert np.all(safe[:, 6] == 1.0)
    positions = STATE[:3] + np.cumsum(safe[:, :3].astype(np.float64), axis=0)  # every target
    assert np.all(positions >= np.array(LIMITS.workspace_low) - 1e-6)
    assert np.all(positions <= np.array(LIMITS.workspace_high) + 1e-6)
    assert positions[-1, 0] == pytest.approx(0.5, abs=1e-6)  # x stopped at the wall
    assert positions[-1, 2] == pytest.approx(0.0, abs=1e-6)  # z stopped at the floor
    assert report.clamped_values > 0 and report.workspace_checked


def test_in_range_actions_pass_unchanged_and_outside_robot_may_only_come_back():
    small = np.full((3, 7), 0.01, np.float32)
    safe, report = make_safe(small, np.array([0.2, 0, 0.2, 0, 0, 0, 1]), LIMITS)
    assert np.array_equal(safe, small) and report.clamped_values == 0
    outside = np.array([0.7, 0, 0.2, 0, 0, 0, 1])  # x beyond the box
    away = np.array([[0.03, 0, 0, 0, 0, 0, 1]], np.float32)
    back = np.array([[-0.03, 0, 0, 0, 0, 0, 1]], np.float32)
    assert make_safe(away, outside, LIMITS)[0][0, 0] == 0.0
    assert make_safe(back, outside, LIMITS)[0][0, 0] == pytest.approx(-0.03)
    _, report = make_safe(small, None, LIMITS)
    assert not report.workspace_checked


def test_the_gate_clamps_a_chunk_and_moves_its_targets_with_the_deltas():
    from intentionvla.core.action_chunk import ActionChunk
    from intentionvla.serve.safety import gate, gated_targets

    actions = np.array([[0.04, 0.2, -0.3, 1.0, -1.0, 0.05, 1.7]] * 5, np.float32)
    normalized = np.zeros((5, 7), np.float32)
    chunk = ActionChunk(actions, STATE[:3] + np.cumsum(actions[:, :3], axis=0), normalized)
    gated, report = gate(chunk, STATE, LIMITS)
    safe, want = make_safe(actions, STATE, LIMITS)
    assert np.array_equal(gated.actions, safe) and report == want
    np.testing.assert_array_equal(gated.targets, gated_targets(safe, STATE))  # where the gated deltas lead
    assert gated.normalized is normalized and chunk.actions is actions  # the model's chunk kept, the input untouched
    assert gate(ActionChunk(actions), None, LIMITS)[0].targets is None
    with pytest.raises(ValueError, match="robot's state"):
        gate(chunk, None, LIMITS)
