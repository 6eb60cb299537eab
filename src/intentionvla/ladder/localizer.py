"""Rung 1's object localizer: where the task's target and placement are, read from a
frozen image feature map, supervised with the simulator's true poses.

Trained through the action loss alone, heads on frozen generic features do not localize
(docs/results.md, rung 1). Given the poses as labels (as the paper's annotation gives the
VLM object boxes to learn from), a small head does; at test time it sees only the image,
the end-effector state and the task, and its estimate takes the place of the true poses
in rung 0's condition, so the action expert reads exactly what rung 0 reads.

    image tokens (B, g*g, C) --conv--> features (B, W, g, g) --1x1--> heat (B, 2T, g, g)
        -- the task's two maps (target, placement) --> (B, 2, g*g) --softmax-->
    keypoints (B, 2, 2) in [-1, 1] (u right, v down) and features pooled under them (B, 2, W)
    [keypoints, pooled, state, task one-hot] --MLP--> heights and doubled-yaw cos/sin
    each keypoint's camera ray meets the plane at its object's height --> x, y
    --> environment state (B, 10), raw units (sim.env.ENVIRONMENT_STATE_NAMES)

x, y come from the camera's geometry, not from the MLP: measured on the 180-demonstration
set, an MLP that maps keypoints to positions memorizes the 150 training scenes (4.7 cm
held-out error across the table for keypoints 2.8 px off), while the ray gives 1.1-2 cm.
Losses: the heat maps' cross-entropy at the grid cell the object projects to, the
keypoints' squared pixel error, and the environment state's squared error (normalized).
"""
from __future__ import annotations

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from .conditions import ENV_STATE_NAMES, PLACEMENT_XYZ, STATE_NAMES, TARGET_XYZ, object_positions

KEYPOINT_WEIGHT = 100.0  # the keypoints' squared error is in [-1, 1] units: (1/112)^2 a pixel at 224 px
# environment-state columns: the two objects' x, y and their heights
_XY = [i for s in (TARGET_XYZ, PLACEMENT_XYZ) for i in range(s.start, s.start + 2)]
_Z = [TARGET_XYZ.start + 2, PLACEMENT_XYZ.start + 2]


class ObjectLocalizer(nn.Module):
    """Frozen image tokens + state + task -> the task's target and placement poses."""

    def __init__(self, image_tokens: int, image_dim: int, num_tasks: int, width: int = 64, hidden: int = 256):
        super().__init__()
        self.grid = int(round(image_tokens ** 0.5))
        if self.grid * self.grid != image_tokens:
            raise ValueError(f"the localizer needs a square map of tokens, got {image_tokens}")
        self.num_tasks = num_tasks
        self.conv = nn.Sequential(nn.Conv2d(image_dim, width, 3, padding=1), nn.GELU(),
                                  nn.Conv2d(width, width, 3, padding=1), nn.GELU())
        self.heat = nn.Conv2d(width, 2 * num_tasks, 1)
        self.log_temperature = nn.Parameter(torch.zeros(()))
        self.register_buffer("coords", torch.linspace(-1.0, 1.0, self.grid), persistent=False)
        self.mlp = nn.Sequential(nn.Linear(2 * (2 + width) + len(STATE_NAMES) + num_tasks, hidden), nn.GELU(),
                                 nn.Linear(hidden, hidden), nn.GELU(), nn.Linear(hidden, len(ENV_STATE_NAMES)))
        # raw <-> normalized units of the state it reads and the poses it writes (set from the training frames)
        for name, size in (("state", len(STATE_NAMES)), ("env", len(ENV_STATE_NAMES))):
            self.register_buffer(f"{name}_mean", torch.zeros(size))
            self.register_buffer(f"{name}_std", torch.ones(size))
        # the camera (set_camera): pixel (u, v, 1) @ ray_basis = a world ray from camera_center
        self.register_buffer("ray_basis", torch.eye(3))
        self.register_buffer("camera_center", torch.zeros(3))
        self.register_buffer("image_size", torch.ones(2))

    def set_camera(self, calibration: dict) -> None:
        """The fixed camera the maps come from (sim.calibration: K, R, t, width, height)."""
        K, R, t = (torch.as_tensor(calibration[k], dtype=torch.float64) for k in ("K", "R", "t"))
        self.ray_basis.copy_((torch.linalg.inv(K).T @ R).float())  # (K^-1 p)^T R = (R^T K^-1 p)^T
        self.camera_center.copy_((-R.T @ t).float())
        self.image_size.copy_(torch.tensor([calibration["width"], calibration["height"]], dtype=torch.float32))

    def on_planes(self, keypoints: torch.Tensor, heights: torch.Tensor) -> torch.Tensor:
        """keypoints (B, K, 2) in [-1, 1], heights (B, K) m -> where their rays meet z = height: (B, K, 2) x, y."""
        pixels = (keypoints + 1) / 2 * self.image_size
        rays = torch.cat([pixels, torch.ones_like(pixels[..., :1])], -1) @ self.ray_basis  # (B, K, 3)
        scale = (heights - self.camera_center[2]) / rays[..., 2]
        return self.camera_center[:2] + scale[..., None] * rays[..., :2]

    def set_statistics(self, state: np.ndarray, env_state: np.ndarray) -> None:
        """Normalization of state (S, 7) and environment state (S, 10) from the training frames."""
        for name, values in (("state", state), ("env", env_state)):
            values = torch.as_tensor(np.asarray(values), dtype=torch.float32)
            getattr(self, f"{name}_mean").copy_(values.mean(0))
            getattr(self, f"{name}_std").copy_(values.std(0).clamp_min(1e-3))

    def forward(self, image: torch.Tensor, state: torch.Tensor, task: torch.Tensor
                ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """image (B, g*g, C), raw state (B, 7), task index (B,) ->
        (heat logits (B, 2, g*g), keypoints (B, 2, 2), raw environment state (B, 10))."""
        b, n, c = image.shape
        features = self.conv(image.float().transpose(1, 2).reshape(b, c, self.grid, self.grid))  # (B, W, g, g)
        heat = self.heat(features).view(b, self.num_tasks, 2, n)[torch.arange(b), task]  # (B, 2, g*g)
        heat = heat / self.log_temperature.exp()
        weights = heat.softmax(-1).view(b, 2, self.grid, self.grid)
        keypoints = torch.stack([(weights.sum(2) * self.coords).sum(-1),  # expected column (u)
                                 (weights.sum(3) * self.coords).sum(-1)], -1)  # expected row (v): (B, 2, 2)
        pooled = torch.einsum("bkn,bwn->bkw", weights.flatten(2), features.flatten(2))  # (B, 2, W)
        state = (state - self.state_mean) / self.state_std
        onehot = F.one_hot(task, self.num_tasks).float()
        env = self.mlp(torch.cat([keypoints.flatten(1), pooled.flatten(1), state, onehot], -1))
        env = env * self.env_std + self.env_mean  # heights and yaws (its x, y are replaced below)
        xy = self.on_planes(keypoints, env[:, _Z])  # (B, 2, 2)
        env = env.index_put((torch.arange(b)[:, None], torch.tensor(_XY)), xy.flatten(1))
        return heat, keypoints, env

    def loss(self, image: torch.Tensor, state: torch.Tensor, task: torch.Tensor, env_state: torch.Tensor,
             pixels: torch.Tensor) -> torch.Tensor:
        """+ true raw environment state (B, 10) and the objects' image positions (B, 2, 2) in
        [-1, 1] -> heat-map cross-entropy + keypoint error + pose error."""
        heat, keypoints, env = self(image, state, task)
        cell = ((pixels + 1) / 2 * self.grid).clamp(0, self.grid - 1e-3).long()  # (B, 2, 2) column, row
        ce = F.cross_entropy(heat.reshape(-1, heat.shape[-1]), (cell[..., 1] * self.grid + cell[..., 0]).reshape(-1))
        keypoint = ((keypoints - pixels) ** 2).sum(-1).mean()
        pose = (((env - env_state) / self.env_std) ** 2).mean()
        return ce + KEYPOINT_WEIGHT * keypoint + pose

    @torch.no_grad()
    def predict(self, image: torch.Tensor, state: torch.Tensor, task: torch.Tensor) -> torch.Tensor:
        """-> raw environment state (B, 10): the estimate rung 0's condition is built from."""
        return self(image, state, task)[2]


def image_positions(env_state: np.ndarray, calibration: dict) -> np.ndarray:
    """Environment state (S, 10) -> the target's and the placement's image positions (S, 2, 2)
    in [-1, 1] (u, v): the localizer's labels."""
    from intentionvla.sim.calibration import project_points

    points = object_positions(env_state)  # (S, 2, 3)
    uv, _ = project_points(calibration, points.reshape(-1, 3))
    size = np.array([calibration["width"], calibration["height"]], dtype=np.float64)
    return (uv / size * 2 - 1).reshape(*points.shape[:-1], 2).astype(np.float32)
