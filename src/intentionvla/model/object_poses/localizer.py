"""The object localizer: where the target and the placement are, read from a frozen image
feature map, supervised with the recorded true poses; and `GroundedPoses`, the policy's
`object_poses` head built on it.

Trained through the action loss alone, heads on frozen generic features do not localize
(the ladder's rung 1 so acts on 0%). Given the poses as labels (as the paper's annotation gives the
VLM object boxes to learn from), a small head does; at test time it sees only the image,
the end-effector state and the task, and its estimate takes the place of the true poses
in rung 0's condition, so the action expert reads exactly what rung 0 reads.

Which objects: a selector vector says it, the task one-hot in rung 1, in the policy the
one-hots of the object and the destination the VLM names (GroundedPoses):

    image tokens (B, g*g, C) --conv--> features (B, W, g, g)
    selector (B, S) --linear--> per object a probe (B, 2, W) and a bias (B, 2)
    heat (B, 2, g*g) = probe . features + bias --softmax-->
    keypoints (B, 2, 2) in [-1, 1] (u right, v down) and features pooled under them (B, 2, W)
    with a fine map (the policy's head: the stride-4 block folded into the tokens' channels):
        a w x w window of the fine map around each keypoint --conv, a second probe, softmax-->
        refined keypoints (B, 2, 2) and fine features pooled under them (B, 2, W)
    [keypoints, pooled, state, selector] --MLP--> heights and doubled-yaw cos/sin
        (readout "per-object": each object's probes from its own one-hot, its height and yaw
        from its own keypoint, pooled features, the state and its one-hot; "joint": the
        probes and one MLP read both objects')
    each keypoint's camera ray meets the plane at its object's height --> x, y
    --> environment state (B, 10), raw units (sim.env.ENVIRONMENT_STATE_NAMES)

x, y come from the camera's geometry, not from the MLP: measured on the 180-demonstration
set, an MLP that maps keypoints to positions memorizes the 150 training scenes (4.7 cm
held-out error across the table for keypoints 2.8 px off), while the ray gives 1.1-2 cm.
The stride-8 map alone leaves the keypoints about 3 px off at 224 px; refined in a window of
the stride-4 map they are under 1 px off (0.9 px instead of 2.7 held out).
The joint readout lets the placement's features move the target's pose: beside the HRI
person's hand, whose look is not in training, the phone's x and height were 2.3 and 0.8 mm
further off than beside a training hand, and as close with the person's hand's features
held at their training mean; a per-object readout cannot be
moved so.
Losses: the heat maps' cross-entropy at the grid cell the object projects to, the
keypoints' squared pixel error, and the environment state's squared error (normalized).
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from intentionvla.core.schema import IMAGE_SIZE

from .namer import KindPresence, TextNamer
from .layout import ENV_STATE_NAMES, PLACEMENT_XYZ, STATE_NAMES, TARGET_XYZ
from ..vision import BLOCK_MAPS

LOGIT_FLOOR = 50.0  # heat-map logits are kept within this of their peak (no subnormal floats)
FINE_WINDOW = 10  # fine cells per side of the refinement window (stride 4: 40 px at 224 px)
OBJECT_ENV_COLUMNS = (range(0, 5), range(5, 10))  # per object (target, placement) its ENV_STATE_NAMES columns
KEYPOINT_WEIGHT = 100.0  # the keypoints' squared error is in [-1, 1] units: (1/112)^2 a pixel at 224 px
# environment-state columns: the two objects' x, y and their heights
_XY = [i for s in (TARGET_XYZ, PLACEMENT_XYZ) for i in range(s.start, s.start + 2)]
_Z = [TARGET_XYZ.start + 2, PLACEMENT_XYZ.start + 2]


def cell_centers(grid: int) -> torch.Tensor:
    """(grid,) the centres of a map's cells along one side, in [-1, 1] image units."""
    return (torch.arange(grid, dtype=torch.float32) + 0.5) / grid * 2 - 1


class Localized(NamedTuple):
    heat: torch.Tensor  # (B, 2, g*g) the coarse heat maps' logits
    coarse: torch.Tensor  # (B, 2, 2) their keypoints, [-1, 1] (u right, v down)
    keypoints: torch.Tensor  # (B, 2, 2) the keypoints the poses are read at (refined, with a fine map)
    env: torch.Tensor  # (B, 10) raw environment state (sim.env.ENVIRONMENT_STATE_NAMES)


def _readout_mlp(inputs: int, hidden: int, outputs: int) -> nn.Sequential:
    return nn.Sequential(nn.Linear(inputs, hidden), nn.GELU(), nn.Linear(hidden, hidden), nn.GELU(),
                         nn.Linear(hidden, outputs))


def _probe_mask(width: int, selector_dim: int, readout: str) -> torch.Tensor:
    """(2 (W + 1), S): which selector columns each object's probe and bias read."""
    if readout == "joint":
        return torch.ones(2 * (width + 1), selector_dim)
    return torch.block_diag(*(torch.ones(width + 1, selector_dim // 2) for _ in range(2)))


def _heat(select: torch.Tensor, features: torch.Tensor, log_temperature: torch.Tensor
          ) -> tuple[torch.Tensor, torch.Tensor]:
    """Per object a probe and a bias (B, 2, W + 1) over features (B, 1 or 2, W, N) -> heat
    logits (B, 2, N) and their softmax weights."""
    heat = (torch.einsum("bkw,bkwn->bkn", select[..., :-1], features.expand(-1, 2, -1, -1)) + select[..., -1:])
    heat = heat / log_temperature.exp()
    # as training sharpens the maps, far cells' weights fall below float32's normal range
    # (e^-87); subnormal arithmetic then slowed each training step 6x here. Cells more than
    # LOGIT_FLOOR below the peak keep weight e^-LOGIT_FLOOR (1e-22), which changes nothing.
    heat = torch.maximum(heat, heat.amax(-1, keepdim=True).detach() - LOGIT_FLOOR)
    return heat, heat.softmax(-1)


class ObjectLocalizer(nn.Module):
    """Frozen image tokens + state + selector -> the selected target's and placement's poses."""

    def __init__(self, image_tokens: int, image_dim: int, selector_dim: int, width: int = 64, hidden: int = 256,
                 fine_channels: int = 0, window: int = FINE_WINDOW, readout: str = "joint"):
        """`fine_channels` > 0: the tokens' last 4 * fine_channels channels are a map of twice
        the resolution folded 2 x 2 into each cell (F.pixel_unshuffle), read to refine the
        keypoints in a `window` x `window` patch of it (in fine cells) around each.
        `readout`: "joint" or "per-object" (the module docstring); per object, the selector
        must be two one-hots, the target's then the placement's (not rung 1's task one-hot)."""
        super().__init__()
        if readout not in ("joint", "per-object"):
            raise ValueError(f"readout must be 'joint' or 'per-object', got {readout!r}")
        if readout == "per-object" and selector_dim % 2:
            raise ValueError(f"a per-object readout needs a selector of two one-hots, got {selector_dim} columns")
        self.grid = int(round(image_tokens ** 0.5))
        if self.grid * self.grid != image_tokens:
            raise ValueError(f"the localizer needs a square map of tokens, got {image_tokens}")
        self.channels, self.coarse_dim, self.fine_channels = image_dim, image_dim - 4 * fine_channels, fine_channels
        if self.coarse_dim < 1 or fine_channels < 0:
            raise ValueError(f"{image_dim} token channels cannot hold a {fine_channels}-channel fine map and a coarse one")
        self.width = width
        self.conv = nn.Sequential(nn.Conv2d(self.coarse_dim, width, 3, padding=1), nn.GELU(),
                                  nn.Conv2d(width, width, 3, padding=1), nn.GELU())
        self.select = nn.Linear(selector_dim, 2 * (width + 1))  # per object: a probe (W) and a bias
        # per object, which selector columns its probes read: all (joint) or its own one-hot
        self.register_buffer("select_mask", _probe_mask(width, selector_dim, readout), persistent=False)
        self.log_temperature = nn.Parameter(torch.zeros(()))
        # each cell's centre in [-1, 1] (pixels and labels use the same convention: cell i spans
        # [i, i + 1] / grid). Saved with the weights: localizers trained before this fix put cell
        # centres at linspace(-1, 1) (up to 2 px off at 224 px) and do not load.
        self.register_buffer("coords", cell_centers(self.grid))
        pooled = width
        if fine_channels:
            self.fine_conv = nn.Sequential(nn.Conv2d(fine_channels, width, 3, padding=1), nn.GELU(),
                                           nn.Conv2d(width, width, 3, padding=1), nn.GELU())
            self.fine_select = nn.Linear(selector_dim, 2 * (width + 1))
            self.fine_log_temperature = nn.Parameter(torch.zeros(()))
            step = 2.0 / (2 * self.grid)  # a fine cell, in [-1, 1] units
            offsets = (torch.arange(window, dtype=torch.float32) - (window - 1) / 2) * step
            # (w*w, 2) u, v offsets of the window's cells from its centre
            self.register_buffer("window_offsets", torch.stack(torch.meshgrid(offsets, offsets, indexing="xy"),
                                                               -1).reshape(-1, 2), persistent=False)
            pooled += width
        self.readout, self.pooled_maps = readout, 1 + bool(fine_channels)
        if readout == "joint":
            self.mlp = _readout_mlp(2 * (2 + pooled) + len(STATE_NAMES) + selector_dim, hidden, len(ENV_STATE_NAMES))
        else:
            self.object_mlps = nn.ModuleList(
                _readout_mlp(2 + pooled + len(STATE_NAMES) + selector_dim // 2, hidden, len(cols))
                for cols in OBJECT_ENV_COLUMNS)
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

    def forward(self, image: torch.Tensor, state: torch.Tensor, selector: torch.Tensor) -> Localized:
        """image (B, g*g, C), raw state (B, 7), selector (B, S) -> Localized: heat logits
        (B, 2, g*g), coarse and (refined) keypoints (B, 2, 2), raw environment state (B, 10)."""
        b, tokens, channels = image.shape
        if (tokens, channels) != (self.grid ** 2, self.channels):
            raise ValueError(f"the localizer reads maps of {self.grid ** 2} tokens x "
                             f"{self.channels} channels, got {tokens} x {channels} "
                             f"(maps cached by an older version? delete the cache)")
        maps = image.float().transpose(1, 2).reshape(b, channels, self.grid, self.grid)  # (B, C, g, g)
        features = self.conv(maps[:, :self.coarse_dim])  # (B, W, g, g)
        selector = selector.float()
        heat, weights = _heat(self._probes(self.select, selector), features.flatten(2)[:, None],
                              self.log_temperature)  # (B, 2, g*g)
        weights = weights.view(b, 2, self.grid, self.grid)
        coarse = torch.stack([(weights.sum(2) * self.coords).sum(-1),  # expected column (u)
                              (weights.sum(3) * self.coords).sum(-1)], -1)  # expected row (v): (B, 2, 2)
        pooled = [torch.einsum("bkn,bwn->bkw", weights.flatten(2), features.flatten(2))]  # (B, 2, W)
        keypoints = coarse
        if self.fine_channels:
            keypoints, fine_pooled = self._refine(F.pixel_shuffle(maps[:, self.coarse_dim:], 2), coarse, selector)
            pooled.append(fine_pooled)
        state = (state - self.state_mean) / self.state_std
        if self.readout == "joint":
            env = self.mlp(torch.cat([keypoints.flatten(1), *(p.flatten(1) for p in pooled), state, selector], -1))
        else:  # each object's MLP on its keypoint, pooled features, the state and its one-hot
            own = selector.view(b, 2, -1)  # (B, 2, V)
            env = torch.cat([mlp(torch.cat([keypoints[:, k], *(p[:, k] for p in pooled), state, own[:, k]], -1))
                             for k, mlp in enumerate(self.object_mlps)], -1)  # (B, 10)
        env = env * self.env_std + self.env_mean  # heights and yaws (its x, y are replaced below)
        xy = self.on_planes(keypoints, env[:, _Z])  # (B, 2, 2)
        env = env.index_put((torch.arange(b)[:, None], torch.tensor(_XY)), xy.flatten(1))
        return Localized(heat, coarse, keypoints, env)

    def _probes(self, select: nn.Linear, selector: torch.Tensor) -> torch.Tensor:
        """selector (B, S) -> per object its probe and bias (B, 2, W + 1), read through select_mask."""
        return F.linear(selector, select.weight * self.select_mask, select.bias).view(-1, 2, self.width + 1)

    def joint_columns(self, k: int) -> dict[str, list[int]]:
        """Object k's (0 target, 1 placement) columns of the joint readout's input, laid out as
        keypoints (2 x 2), each pooled map (2 x W), state, selector (2 x V): its "keypoint",
        "pooled" (every map's), the shared "state" and its "selector" one-hot."""
        w, objects, offset = self.width, self.select.in_features // 2, 4
        pooled = []
        for _ in range(self.pooled_maps):
            pooled += range(offset + k * w, offset + (k + 1) * w)
            offset += 2 * w
        state = list(range(offset, offset + len(STATE_NAMES)))
        offset += len(STATE_NAMES)
        return {"keypoint": [2 * k, 2 * k + 1], "pooled": pooled, "state": state,
                "selector": list(range(offset + k * objects, offset + (k + 1) * objects))}

    @torch.no_grad()
    def split_readout(self) -> None:
        """Turn a joint readout into a per-object one: each object's probes and MLP start
        from the joint weights on that object's inputs and outputs (the other object's inputs
        dropped); train it after."""
        if self.readout != "joint":
            raise ValueError(f"the localizer's readout is already {self.readout!r}")
        first, last = self.mlp[0], self.mlp[-1]
        mlps = nn.ModuleList()
        for k, outputs in enumerate(OBJECT_ENV_COLUMNS):
            columns = [c for part in self.joint_columns(k).values() for c in part]
            mlp = _readout_mlp(len(columns), first.out_features, len(outputs)).to(first.weight)
            mlp.load_state_dict({"0.weight": first.weight[:, columns], "0.bias": first.bias,
                                 "2.weight": self.mlp[2].weight, "2.bias": self.mlp[2].bias,
                                 "4.weight": last.weight[list(outputs)], "4.bias": last.bias[list(outputs)]})
            mlps.append(mlp)
        del self.mlp
        self.object_mlps, self.readout = mlps, "per-object"
        self.select_mask.copy_(_probe_mask(self.width, self.select.in_features, self.readout))

    @torch.no_grad()
    def add_objects(self, extra: int) -> None:
        """A selector of two one-hots over V objects -> over V + `extra` (appended to each):
        every layer that reads the selector gets zero columns for the new objects, so what
        it computes for the old ones is unchanged; train it after."""
        old = self.select.in_features // 2
        if extra < 1 or self.select.in_features % 2:
            raise ValueError(f"add_objects grows a selector of two one-hots by >= 1 object, got {extra}")
        new = old + extra

        def grown(layer: nn.Linear, start: int, halves: int) -> nn.Linear:
            # the selector's columns are layer.weight[:, start:], `halves` one-hots of `old` each
            out = nn.Linear(start + halves * new, layer.out_features).to(layer.weight)
            out.weight.zero_()
            out.weight[:, :start] = layer.weight[:, :start]
            for h in range(halves):
                out.weight[:, start + h * new:start + h * new + old] = layer.weight[:, start + h * old:start + (h + 1) * old]
            out.bias.copy_(layer.bias)
            return out

        self.select = grown(self.select, 0, 2)
        if self.fine_channels:
            self.fine_select = grown(self.fine_select, 0, 2)
        if self.readout == "joint":
            self.mlp[0] = grown(self.mlp[0], self.mlp[0].in_features - 2 * old, 2)
        else:
            for mlp in self.object_mlps:
                mlp[0] = grown(mlp[0], mlp[0].in_features - old, 1)
        self.select_mask = _probe_mask(self.width, 2 * new, self.readout).to(self.select.weight)

    def _refine(self, fine: torch.Tensor, coarse: torch.Tensor, selector: torch.Tensor
                ) -> tuple[torch.Tensor, torch.Tensor]:
        """fine map (B, Cf, 2g, 2g), coarse keypoints (B, 2, 2), selector (B, S) -> refined
        keypoints (B, 2, 2) and the fine features pooled under them (B, 2, W)."""
        b, cells = fine.shape[0], self.window_offsets.shape[0]
        side = int(round(cells ** 0.5))
        points = coarse.detach()[:, :, None] + self.window_offsets  # (B, 2, w*w, 2): each window's cells
        patches = F.grid_sample(fine, points.view(b, 2 * side, side, 2), align_corners=False)  # (B, Cf, 2w, w)
        patches = patches.view(b, -1, 2, side, side).transpose(1, 2).reshape(b * 2, -1, side, side)
        features = self.fine_conv(patches).view(b, 2, self.width, cells)  # (B, 2, W, w*w)
        _, weights = _heat(self._probes(self.fine_select, selector), features,
                           self.fine_log_temperature)  # (B, 2, w*w)
        return (torch.einsum("bkn,bknc->bkc", weights, points),
                torch.einsum("bkn,bkwn->bkw", weights, features))

    def loss(self, image: torch.Tensor, state: torch.Tensor, selector: torch.Tensor, env_state: torch.Tensor,
             pixels: torch.Tensor) -> torch.Tensor:
        """+ true raw environment state (B, 10) and the objects' image positions (B, 2, 2) in
        [-1, 1] -> heat-map cross-entropy + keypoint error (coarse and refined) + pose error."""
        return self.loss_of(self(image, state, selector), env_state, pixels)

    def loss_of(self, out: Localized, env_state: torch.Tensor, pixels: torch.Tensor) -> torch.Tensor:
        """`loss` on a forward's output (for a caller that also reads the output otherwise)."""
        cell = ((pixels + 1) / 2 * self.grid).clamp(0, self.grid - 1e-3).long()  # (B, 2, 2) column, row
        ce = F.cross_entropy(out.heat.reshape(-1, out.heat.shape[-1]),
                             (cell[..., 1] * self.grid + cell[..., 0]).reshape(-1))
        keypoint = ((out.coarse - pixels) ** 2).sum(-1).mean()
        if self.fine_channels:
            keypoint = keypoint + ((out.keypoints - pixels) ** 2).sum(-1).mean()
        pose = (((out.env - env_state) / self.env_std) ** 2).mean()
        return ce + KEYPOINT_WEIGHT * keypoint + pose

    @torch.no_grad()
    def predict(self, image: torch.Tensor, state: torch.Tensor, selector: torch.Tensor) -> torch.Tensor:
        """-> raw environment state (B, 10): the estimate the pose condition is built from."""
        return self(image, state, selector).env


POSE_MAP_LAYER = 6  # the MobileNetV2 block the localizer reads: 32 channels at stride 8 (measured best, rung 1)
POSE_MAP_CHANNELS, POSE_MAP_STRIDE = BLOCK_MAPS[POSE_MAP_LAYER]
FINE_MAP_LAYER = 3  # the block its keypoints are refined in: 24 channels at stride 4
FINE_MAP_CHANNELS = BLOCK_MAPS[FINE_MAP_LAYER][0]
POSE_TOKEN_CHANNELS = POSE_MAP_CHANNELS + 4 * FINE_MAP_CHANNELS  # the two, one token per stride-8 cell
POSE_MAPS_ID = f"mobilenet_v2 block {POSE_MAP_LAYER} + block {FINE_MAP_LAYER} unshuffled"  # what a cache holds


def pose_maps(trunk: nn.Module, images: torch.Tensor) -> torch.Tensor:
    """A MobileNetV2Features (model.vision) cut after POSE_MAP_LAYER, (B, S, S, 3) uint8 ->
    (B, (S/8)^2, 128): per stride-8 cell its block-6 features (32) and the 2 x 2 stride-4
    block-3 cells it covers (4 x 24, F.pixel_unshuffle; ObjectLocalizer unfolds them)."""
    fine = trunk(images, upto=FINE_MAP_LAYER)  # (B, 24, S/4, S/4)
    return pack_maps(trunk.features[FINE_MAP_LAYER + 1:POSE_MAP_LAYER + 1](fine), fine)


def pack_maps(coarse: torch.Tensor, fine: torch.Tensor) -> torch.Tensor:
    """coarse (B, C, g, g) and fine (B, Cf, 2g, 2g) maps -> tokens (B, g*g, C + 4 Cf): each
    coarse cell with the 2 x 2 fine cells it covers (ObjectLocalizer with fine_channels=Cf)."""
    return torch.cat([coarse, F.pixel_unshuffle(fine, 2)], 1).flatten(2).transpose(1, 2)
CONDITION_MIN_STD, CONDITION_CLIP = 0.02, 3.0


class GroundedPoses(nn.Module):
    """The policy's `object_poses` head: the objects the VLM names, located in a frozen
    early CNN map and handed to the DiT as pose tokens.

        image (B, S, S, 3) uint8 --MobileNetV2 blocks 0-6 (ImageNet, frozen)--> maps (B, (S/8)^2, 128)
            (block 6 at stride 8 + block 3 at stride 4 folded in: pose_maps)
        selector states (B, K, D) --mean, LayerNorm, linear--> object logits (B, 2, V)
            which object moves and where it goes, of the V `objects`; argmax, one-hot --> selector (B, 2V)
        maps + end-effector state + selector --ObjectLocalizer--> poses (B, 10)
        pose_condition(state, poses) (B, 25) --normalize, MLP--> pose tokens (B, N, D_diff)

    The VLM says what (the instruction and its reasoning name the objects), the localizer
    where: a frozen VLM's image tokens do not carry positions precisely enough to act
    (frozen pretrained image features read through the action loss alone: the ladder's rung 1
    acts on 0%). The choice is a one-hot, as rung 1's task one-hot: fed the pooled states
    themselves, the localizer also read the scene from them and, when the VLM's own reasoning
    differed from the annotation's, put its heat map on the wrong object (4 of 15 rollouts
    succeeded; told a classifier's one-hot instead, 17 of 37). The selector state is the mean of the
    prompt's text tokens' final states (K = 1; it precedes the reasoning, so training and
    inference see the same). Trained with the
    recorded poses and the annotation's two objects as labels; the localizer and the DiT
    read the true ones in training (teacher forcing) and the estimates at inference.
    With `namer_dim` > 0 (PolicyConfig.pose.namer "text") a text namer (model.object_poses.namer) names
    the objects from the instruction's sentence embedding instead, among kinds that grounding
    scenes taught the localizer (add_objects; train.pose_head).
    """

    def __init__(self, selector_dim: int, num_tokens: int, token_dim: int, objects: list[str] | tuple[str, ...],
                 image_size: int = IMAGE_SIZE, hidden: int = 256, readout: str = "joint", namer_dim: int = 0):
        super().__init__()
        from .layout import POSE_CONDITION_NAMES
        from ..vision import MobileNetV2Features

        if image_size % POSE_MAP_STRIDE:
            raise ValueError(f"object_poses needs an image side divisible by {POSE_MAP_STRIDE}, got {image_size}")
        self.image_size, self.num_tokens, self.token_dim = image_size, num_tokens, token_dim
        self.objects = tuple(objects)
        trunk = MobileNetV2Features()
        trunk.features = trunk.features[:POSE_MAP_LAYER + 1]
        self.trunk = trunk.requires_grad_(False).eval()
        grid = image_size // POSE_MAP_STRIDE
        self.selector_norm = nn.LayerNorm(selector_dim)
        self.classifier = nn.Linear(selector_dim, 2 * len(self.objects))  # (object, destination) logits
        self.localizer = ObjectLocalizer(grid * grid, POSE_TOKEN_CHANNELS, 2 * len(self.objects),
                                         fine_channels=FINE_MAP_CHANNELS, readout=readout)
        width = len(POSE_CONDITION_NAMES)
        self.encoder = nn.Sequential(nn.Linear(width, hidden), nn.GELU(), nn.Linear(hidden, num_tokens * token_dim))
        self.register_buffer("condition_mean", torch.zeros(width))
        self.register_buffer("condition_std", torch.ones(width))
        self.namer = TextNamer(len(self.objects), namer_dim) if namer_dim else None
        self.presence = KindPresence(POSE_TOKEN_CHANNELS, len(self.objects)) if namer_dim else None

    def train(self, mode: bool = True) -> GroundedPoses:
        super().train(mode)
        self.trunk.eval()  # frozen BatchNorm statistics, always
        return self

    def load_trunk(self, pretrained: nn.Module) -> None:
        """Take blocks 0-6 of a pretrained MobileNetV2Features (model.vision)."""
        self.trunk.features.load_state_dict(pretrained.features[:POSE_MAP_LAYER + 1].state_dict())

    def set_statistics(self, state: np.ndarray, env_state: np.ndarray, condition: np.ndarray) -> None:
        """Normalization from the training frames: raw state (S, 7), poses (S, 10), pose condition (S, 25)."""
        self.localizer.set_statistics(state, env_state)
        condition = torch.as_tensor(np.asarray(condition), dtype=torch.float32)
        self.condition_mean.copy_(condition.mean(0))
        self.condition_std.copy_(condition.std(0).clamp_min(CONDITION_MIN_STD))

    @torch.no_grad()
    def maps(self, images: np.ndarray | torch.Tensor) -> torch.Tensor:
        """(B, H, W, 3) uint8 RGB -> (B, (S/8)^2, 128) float32 frozen maps (resized to S = image_size; pose_maps)."""
        x = torch.as_tensor(np.asarray(images) if not isinstance(images, torch.Tensor) else images)
        if x.ndim != 4 or x.shape[-1] != 3 or x.dtype != torch.uint8:
            raise ValueError(f"images must be (B, H, W, 3) uint8 RGB, got {tuple(x.shape)} {x.dtype}")
        if tuple(x.shape[1:3]) != (self.image_size, self.image_size):
            x = F.interpolate(x.permute(0, 3, 1, 2).float(), size=(self.image_size, self.image_size),
                              mode="bilinear", antialias=True, align_corners=False)
            x = x.round().clamp(0, 255).to(torch.uint8).permute(0, 2, 3, 1)
        return pose_maps(self.trunk, x.to(self.condition_mean.device))  # (B, (S/8)^2, 128)

    def object_index(self, pairs) -> torch.Tensor:
        """[(object, destination) names] -> (B, 2) indices into `objects`; an unknown name is named."""
        unknown = sorted({n for pair in pairs for n in pair} - set(self.objects))
        if unknown:
            raise ValueError(f"object(s) {unknown} are not among this head's objects {list(self.objects)}")
        return torch.tensor([[self.objects.index(n) for n in pair] for pair in pairs], dtype=torch.long)

    def object_logits(self, states: torch.Tensor) -> torch.Tensor:
        """(B, K, D) selector states -> (B, 2, V) logits: which object moves, where it goes."""
        return self.classifier(self.selector_norm(states.float().mean(1))).view(-1, 2, len(self.objects))

    def selector(self, index: torch.Tensor) -> torch.Tensor:
        """(B, 2) object indices -> (B, 2V) the localizer's selector (two one-hots)."""
        return F.one_hot(index, len(self.objects)).float().flatten(1)

    def pair_selector(self, pairs: list[tuple[str, str] | None]) -> torch.Tensor:
        """Per sample the (target, destination) a reasoning names, or None -> (B, 2V) selector:
        the pair's one-hots, zeros for a name the head does not know or for no pair (the
        localizer is then told no object: nothing else picks one)."""
        select = torch.zeros(len(pairs), 2, len(self.objects))
        for row, pair in enumerate(pairs):
            for k, name in enumerate(pair or ()):
                if name in self.objects:
                    select[row, k, self.objects.index(name)] = 1.0
        return select.flatten(1)

    def estimate(self, maps: torch.Tensor, states: torch.Tensor, state: torch.Tensor,
                 named: torch.Tensor | None = None) -> torch.Tensor:
        """maps (B, T, 128), selector states (B, K, D), raw state (B, 7) -> estimated raw
        poses (B, 10) of the objects the classifier names from the states, or of `named`
        (B, 2) indices (the text namer's)."""
        if named is None:
            with torch.no_grad():
                named = self.object_logits(states).argmax(-1)  # (B, 2)
        return self.localizer.predict(maps, state, self.selector(named))

    @torch.no_grad()
    def add_objects(self, names: list[str] | tuple[str, ...]) -> None:
        """Objects the head can be told beyond its own (appended, in order): the classifier's
        new logits start far below (never named until trained), the localizer's selector
        grows (ObjectLocalizer.add_objects), a text namer is rebuilt for the new count
        (refit it: train.pose_head.fit_text_namer)."""
        names = [n for n in dict.fromkeys(names) if n not in self.objects]
        if not names:
            return
        old, new = len(self.objects), len(self.objects) + len(names)
        classifier = nn.Linear(self.classifier.in_features, 2 * new).to(self.classifier.weight)
        classifier.weight.zero_()
        classifier.bias.fill_(float(self.classifier.bias.min()) - 100.0)
        for slot in range(2):
            classifier.weight[slot * new:slot * new + old] = self.classifier.weight[slot * old:(slot + 1) * old]
            classifier.bias[slot * new:slot * new + old] = self.classifier.bias[slot * old:(slot + 1) * old]
        self.classifier = classifier
        self.localizer.add_objects(len(names))
        self.objects = (*self.objects, *names)
        if self.namer is not None:
            self.set_text_namer(self.namer.dim)

    def set_text_namer(self, dim: int) -> None:
        """A new text namer over `dim`-wide sentence embeddings and a new presence head, for
        the head's objects (train.pose_head fits them)."""
        device = self.condition_mean.device
        self.namer = TextNamer(len(self.objects), dim).to(device)
        self.presence = KindPresence(POSE_TOKEN_CHANNELS, len(self.objects)).to(device)

    @torch.no_grad()
    def name_objects(self, maps: torch.Tensor, instructions: list[str], encoder) -> torch.Tensor:
        """The text namer's choice (B, 2), weighed by which kinds the maps (B, T, 128) show."""
        return self.namer.name(instructions, encoder, self.presence(maps))

    def tokens(self, condition: torch.Tensor) -> torch.Tensor:
        """Raw pose condition (B, 25) (model.object_poses.pose_condition) -> pose tokens (B, N, D_diff)."""
        z = ((condition.float() - self.condition_mean) / self.condition_std).clamp(-CONDITION_CLIP, CONDITION_CLIP)
        return self.encoder(z).view(-1, self.num_tokens, self.token_dim)

    def loss(self, maps: torch.Tensor, states: torch.Tensor, state: torch.Tensor, env_state: torch.Tensor,
             pixels: torch.Tensor, objects: torch.Tensor) -> torch.Tensor:
        """maps, selector states (B, K, D), raw state + true raw poses (B, 10), their image
        positions (B, 2, 2) in [-1, 1] and the two objects' indices (B, 2) -> the localizer's
        loss (told the true objects) + the objects' cross-entropy from the selector states."""
        logits = self.object_logits(states)  # (B, 2, V)
        named = F.cross_entropy(logits.reshape(-1, logits.shape[-1]), objects.reshape(-1))
        return named + self.localizer.loss(maps, state, self.selector(objects), env_state, pixels)

    def presence_loss(self, maps: torch.Tensor, batch: dict[str, torch.Tensor]) -> torch.Tensor:
        """The presence head's loss on the frames whose scene is known (batch "scene" (B, V),
        "scene_known" (B,); train.pose_head.scene_labels); 0 without a presence head or
        such frames."""
        known = batch.get("scene_known")
        if self.presence is None or known is None or not known.any():
            return maps.new_zeros(())
        return self.presence.loss(maps[known], batch["scene"][known])
