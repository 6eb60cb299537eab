"""Small LeRobot v3.0 datasets written with the real writer from scripted trajectories
(used where a test needs control the simulator does not give: many episodes, exact
geometry). Real recordings come from the `recorded` fixture in conftest.py."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from intentionvla.core.projection import project_points

H, W = 48, 64


def look_at_calibration(eye, target, width=W, height=H, fovy_deg=60.0) -> dict:
    """An OpenCV camera at ``eye`` looking at ``target`` (world z up)."""
    eye, target = np.asarray(eye, float), np.asarray(target, float)
    z = target - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, [0, 0, 1.0])
    x /= np.linalg.norm(x)
    R = np.stack([x, np.cross(z, x), z])  # rows: camera axes in world coordinates
    f = 0.5 * height / np.tan(np.radians(fovy_deg) / 2)
    return {"camera": "front", "width": width, "height": height,
            "K": [[f, 0, width / 2], [0, f, height / 2], [0, 0, 1]], "R": R.tolist(), "t": (-R @ eye).tolist()}


def scripted_pick_place():
    """Reach forward-left and down to the phone, grasp, lift, carry right to the hand,
    release: (T=55, 3) positions and (T,) gripper opening."""
    a, b, c = np.array([0.3, 0.0, 0.3]), np.array([0.45, 0.15, 0.1]), np.array([0.45, -0.2, 0.25])
    pos = np.concatenate([np.linspace(a, b, 20), np.repeat(b[None], 5, 0), np.linspace(b, b + [0, 0, 0.15], 10),
                          np.linspace(b + [0, 0, 0.15], c, 15), np.repeat(c[None], 5, 0)])
    grip = np.ones(len(pos))
    grip[22:50] = 0.2  # closed on the phone from frame 22, released at frame 50
    return pos, grip


def box_around(calib: dict, centre: np.ndarray, half: float = 0.03) -> np.ndarray:
    corners = centre + half * np.array([[i, j, k] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)])
    uv, _ = project_points(calib, corners)
    box = np.array([*uv.min(0), *uv.max(0)])
    return np.clip(box, 0, [W, H, W, H])


def synthetic_episode(calib: dict, seed: int):
    """frames, video and meta of one pick-and-place episode."""
    rng = np.random.default_rng(seed)
    pos, grip = scripted_pick_place()
    pos = pos + rng.normal(0, 0.002, pos.shape)
    T = len(pos)
    state = np.zeros((T, 7), np.float32)
    state[:, :3], state[:, 6] = pos, grip
    action = np.zeros((T, 7), np.float32)
    action[:-1, :3] = pos[1:] - pos[:-1]
    action[:, 6] = grip
    phone = np.where((grip < 0.5)[:, None], pos, pos[21])  # carried once grasped
    boxes = np.full((T, 6, 4), np.nan, np.float32)
    video = np.zeros((T, H, W, 3), np.uint8)
    hand = np.array([0.45, -0.2, 0.02])  # where the phone is carried to
    for t in range(T):
        boxes[t, 0] = box_around(calib, phone[t])
        boxes[t, 2] = box_around(calib, hand, half=0.05)
        x1, y1, x2, y2 = boxes[t, 0].astype(int)
        video[t, y1:y2, x1:x2] = (200, 60, 60)
    frames = {"observation.state": state, "observation.joints": np.zeros((T, 8), np.float32),
              "action": action, "observation.gt_boxes": boxes}
    meta = {"task_id": "phone_in_hand", "instruction": f"I want to call my friend ({seed})",
            "instruction_kind": "intention", "target_object": "phone", "placement_object": "hand",
            "object_names": ["phone", "rag", "hand"], "calibration": {"front": calib}, "seed": seed}
    return frames, video, meta


def write_synthetic_dataset(root: Path, episodes: int = 2) -> Path:
    from intentionvla.data.lerobot_v3 import LeRobotV3Writer

    # The camera sees the reach but the carry's right end leaves the view.
    calib = look_at_calibration([1.1, 0.25, 0.6], [0.4, 0.1, 0.1], fovy_deg=30.0)
    with LeRobotV3Writer(root, fps=10, cameras=("front",), image_shape=(H, W)) as writer:
        for seed in range(episodes):
            frames, video, meta = synthetic_episode(calib, seed)
            writer.add_episode(frames, {"front": video}, meta)
        writer.finalize()
    return root
