"""The object-pose head's settings (PolicyConfig.pose): which objects it can locate, what
names them, and how its localizer reads their height and yaw."""
from __future__ import annotations

from dataclasses import dataclass, field

# How the pose head's localizer reads each object's height and yaw (localizer.ObjectLocalizer):
# "joint", one MLP from both objects' keypoints and features, or "per-object", each object's
# from its own only (the sim-best recipe refines to it).
POSE_READOUTS = ("joint", "per-object")
# What names the objects the pose head's localizer is told (localizer.GroundedPoses): "vlm",
# its classifier over the mean of the VLM's prompt text states; "text", a namer over a
# pretrained sentence encoder's embedding of the instruction (namer; `train localizer
# --namer text`); "reasoning", the pair the policy's own decoded reasoning names
# ("<target> to <destination>: ...", core.grammar.named_pair).
POSE_NAMERS = ("vlm", "text", "reasoning")


@dataclass
class PoseHeadConfig:
    """The object-pose head (PolicyConfig.pose): which objects it can locate and what names them."""

    # The objects the head can be told to locate (a target and a destination each); stage 1
    # fills it from the dataset's annotation (annotate.formats.pose_objects).
    objects: list[str] = field(default_factory=list)
    # What names them (POSE_NAMERS): the VLM's classifier over its prompt states, a text namer
    # over the instruction, or the pair the policy's own decoded reasoning names.
    namer: str = "vlm"
    # With namer "text": the sentence encoder's folder ("": all-MiniLM-L6-v2 from its wheel).
    text_encoder: str = ""
    # What the localizer reads an object's height and yaw from (POSE_READOUTS).
    readout: str = "joint"

    def validate(self) -> None:
        for name, value, choices in (("namer", self.namer, POSE_NAMERS), ("readout", self.readout, POSE_READOUTS)):
            if value not in choices:
                raise ValueError(f"pose.{name} must be one of {list(choices)}, got {value!r}")
        if len(set(self.objects)) < 2 or len(set(self.objects)) != len(self.objects):
            raise ValueError(f"pose.objects needs two or more distinct object names (stage 1 reads them from the "
                             f"dataset's annotation), got {self.objects!r}")
