"""The robot and dataset contracts every stage shares: the cameras, image size and control
rate of a recording, the state and action layout (docs/architecture.md has the
conventions), the per-frame features of a simulator recording, and where a dataset
declares the objects its instructions may name.
"""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

CAMERA = "front"  # the camera the policies see (the simulator also renders "wrist")
CAMERAS = ("front", "wrist")
IMAGE_SIZE = 224  # px, square: what the simulator renders and the policies are built for
CONTROL_FPS = 10  # control steps per second: the robot's rate and the dataset's fps

STATE_NAMES = ("x", "y", "z", "roll", "pitch", "yaw", "gripper")  # end-effector pose + opening
ACTION_NAMES = ("dx", "dy", "dz", "droll", "dpitch", "dyaw", "gripper")  # pose deltas + command
STATE_DIM, ACTION_DIM = len(STATE_NAMES), len(ACTION_NAMES)

# info.json["source"][OBJECT_VOCABULARY]: the objects (in words) a recording's instructions may
# name; a policy trained on it decodes its reasoning under them (train.stage1.reasoning_objects).
OBJECT_VOCABULARY = "object_vocabulary"


@dataclass(frozen=True)
class FeatureSpec:
    """One per-frame feature: dtype ("float32", "int64"), shape, axis names."""

    dtype: str
    shape: tuple[int, ...]
    names: list | None = None
    allow_nan: bool = False

    def to_info(self) -> dict:
        return {"dtype": self.dtype, "shape": list(self.shape), "names": self.names}


# Per-frame features of a simulator recording.
ROBOT_FEATURES: dict[str, FeatureSpec] = {
    "observation.state": FeatureSpec("float32", (STATE_DIM,), list(STATE_NAMES)),
    "observation.joints": FeatureSpec(
        "float32", (8,),
        ["waist", "shoulder", "elbow", "forearm_roll", "wrist_angle", "wrist_rotate",
         "left_finger", "right_finger"],
    ),
    "action": FeatureSpec("float32", (ACTION_DIM,), list(ACTION_NAMES)),
    # rows follow the episode's object_names, NaN padded; columns are pixel x1 y1 x2 y2
    "observation.gt_boxes": FeatureSpec("float32", (6, 4), ["object", "xyxy"], allow_nan=True),
}


def declared_objects(info: Mapping[str, Any]) -> list[str]:
    """The object vocabulary a dataset's info.json declares ([] when it declares none)."""
    source = info.get("source")
    names = source.get(OBJECT_VOCABULARY, []) if isinstance(source, Mapping) else []
    if not isinstance(names, list) or not all(isinstance(n, str) and n for n in names):
        raise ValueError(f"info.json source.{OBJECT_VOCABULARY} must be a list of object names, got {names!r}")
    return names
