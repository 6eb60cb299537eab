"""The object-pose head, in one home (not in the paper; PolicyConfig.pose):

    config        PoseHeadConfig: its objects, what names them, the localizer's readout
    layout        the objects' poses as the action expert reads them (ENV_STATE_NAMES,
                  pose_condition, image_positions, fixed_calibration); numpy only
    localizer     ObjectLocalizer (frozen CNN maps -> poses) and GroundedPoses, the head
                  the policy holds as `policy.object_poses`
    namer         the text namer and the presence head (PoseHeadConfig.namer "text")
    text_encoder  the sentence encoder the text namer reads

Its training side is train.pose_head. The layout's names are importable from here (the
contract the simulator, the annotation and the ladder share); the torch modules are not,
so reading the layout loads no torch.
"""
from .layout import (ENV_STATE_KEY, ENV_STATE_NAMES, PLACEMENT_XYZ, POSE_CONDITION_NAMES, STATE_NAMES, TARGET_XYZ,
                     check_env_state, check_env_state_names, check_state, fixed_calibration, image_positions,
                     object_positions, pose_condition)

__all__ = ["ENV_STATE_KEY", "ENV_STATE_NAMES", "PLACEMENT_XYZ", "POSE_CONDITION_NAMES", "STATE_NAMES", "TARGET_XYZ",
           "check_env_state", "check_env_state_names", "check_state", "fixed_calibration", "image_positions",
           "object_positions", "pose_condition"]
