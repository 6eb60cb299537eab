"""A rung of the diagnostic ladder: a condition encoder in front of the policy's own
action expert (connector + DiT + diffusion), its checkpoint, and its eval-harness policy.

    privileged: condition (B, F) --normalize--> --encoder MLP--> tokens (B, N, D)
    vision:     image tokens (B, T, C) + state + task --ObjectLocalizer--> estimated poses
                --> rung 0's condition (B, F) --encoder MLP--> tokens (B, N, D)
    tokens --ActionExpert (connector, DiT, DDIM)--> normalized chunk (B, H, A) --unnormalize--> (B, H, A)

The action expert is built from the same `PolicyConfig` fields as IntentionVLA's, so a
rung measures exactly the action path the real policy uses; only the condition differs.
"""
from __future__ import annotations

import json
import os
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from safetensors.torch import load_file, save_file
from torch import nn

from intentionvla.core.atomic import read_json
from intentionvla.core.schema import CAMERA, IMAGE_SIZE
from intentionvla.core.policy import SeededPolicy
from intentionvla.model.action_head import ActionExpert, snap_gripper
from intentionvla.model.action_space import target_reply, world_targets
from intentionvla.model.checkpoint import checkpoint_dir
from intentionvla.model.configuration_intentionvla import PolicyConfig
from intentionvla.model.object_poses.localizer import FINE_MAP_CHANNELS, ObjectLocalizer
from intentionvla.model.normalization import Normalizer

from .conditions import RUNGS, privileged_condition, task_onehot
from .vision import FINAL_LAYER, image_tokens, refines

RUNG_FORMAT = 3  # 3: the vision rung is read only through its localizer
CONFIG_FILE, WEIGHTS_FILE, NORMALIZATION_FILE = "rung.json", "model.safetensors", "normalization.json"


@dataclass
class RungConfig:
    rung: str
    condition_names: list[str]
    tasks: list[str]  # the task one-hot's order
    expert: PolicyConfig = field(default_factory=PolicyConfig)  # action-expert fields only are used
    encoder_hidden: int = 256
    image_tokens: int = 0  # vision rung: frozen image tokens per frame (0: no image)
    image_dim: int = 0  # their width (MobileNetV2: 1280)
    camera: str = CAMERA
    image_size: int = IMAGE_SIZE
    vision_layer: int = FINAL_LAYER  # the frozen trunk's block whose map is read (ladder.vision)

    @property
    def localizes(self) -> bool:
        """A vision rung: its image is read only through its object localizer (poses estimated
        by a head trained on the true poses, read as rung 0 reads them)."""
        return bool(self.image_tokens)

    @property
    def refined(self) -> bool:
        """Its localizer refines the keypoints in the stride-4 block (ladder.vision.refines)."""
        return self.localizes and refines(self.vision_layer)

    def to_dict(self) -> dict[str, Any]:
        return {**asdict(self), "expert": self.expert.to_dict(), "format": RUNG_FORMAT}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> RungConfig:
        if data.get("format") != RUNG_FORMAT:
            raise ValueError(f"rung checkpoint format {data.get('format')!r} is not {RUNG_FORMAT} (a rung trained "
                             f"before the vision rung changed: train it again, e.g. in a new --out)")
        if data.get("rung") not in RUNGS:
            raise ValueError(f"unknown rung {data.get('rung')!r}; known: {', '.join(RUNGS)}")
        data = {k: v for k, v in data.items() if k != "format"}
        return cls(**{**data, "expert": PolicyConfig.from_dict(data["expert"])})


class RungModel(nn.Module):
    def __init__(self, config: RungConfig):
        super().__init__()
        self.config = config
        e = config.expert
        n, d = e.num_queries, e.diffusion_hidden
        self.num_tokens, self.token_dim = n, d
        self.localizer = (ObjectLocalizer(config.image_tokens, config.image_dim, len(config.tasks),
                                          fine_channels=FINE_MAP_CHANNELS if config.refined else 0)
                          if config.localizes else None)
        self.encoder = nn.Sequential(nn.Linear(len(config.condition_names), config.encoder_hidden), nn.GELU(),
                                     nn.Linear(config.encoder_hidden, n * d))
        self.action_expert = ActionExpert.from_config(e, vlm_dim=d)

    def tokens(self, condition: torch.Tensor) -> torch.Tensor:
        """(B, F) normalized condition -> (B, N, D) condition tokens."""
        return self.encoder(condition).view(-1, self.num_tokens, self.token_dim)

    def forward(self, batch: dict[str, torch.Tensor]) -> torch.Tensor:
        """Diffusion MSE of batch {"condition" (B, F), "actions" (B, H, A)} [+ the localizer's
        loss on "image" (B, T, C), "state" (B, 7), "task" (B,), "env_state" (B, 10), "pixels" (B, 2, 2)]."""
        loss = self.action_expert.loss(self.tokens(batch["condition"]), batch["actions"],
                                       int(batch.get("n_noise_samples", 1)))
        if self.localizer is not None:
            onehot = nn.functional.one_hot(batch["task"], len(self.config.tasks)).float()  # the selector
            loss = loss + self.localizer.loss(batch["image"], batch["state"], onehot, batch["env_state"],
                                              batch["pixels"])
        return loss

    @staticmethod
    def loss_weight(batch: dict[str, Any]) -> int:
        return int(batch["actions"].shape[0])

    def sample(self, condition: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
        """(B, F) normalized condition -> (B, H, A) normalized actions."""
        return self.action_expert.sample(self.tokens(condition), generator=generator)


def rung_env_kwargs(config: RungConfig) -> dict[str, Any]:
    """What the simulator must render for a rung: nothing (privileged) or its camera."""
    return {"cameras": (config.camera,), "image_size": config.image_size} if config.image_tokens else {"cameras": ()}


# ------------------------------------------------------------------------ checkpoints
def save_rung(model: RungModel, normalizer: Normalizer, out: str | os.PathLike, extra: dict[str, Any],
              write_extra=None) -> Path:
    """Atomic: written beside `out`, then swapped into place."""
    out = Path(out)
    with checkpoint_dir(out) as tmp:
        (tmp / CONFIG_FILE).write_text(json.dumps({**model.config.to_dict(), "extra": extra}, indent=2))
        state = {k: v.detach().float().contiguous().cpu() for k, v in model.state_dict().items()}
        save_file(state, str(tmp / WEIGHTS_FILE), metadata={"format": "pt"})
        normalizer.save(tmp / NORMALIZATION_FILE)
        if write_extra is not None:
            write_extra(tmp)
    return out


def is_rung_checkpoint(path: str | os.PathLike) -> bool:
    return (Path(path) / CONFIG_FILE).is_file()


def rung_extra(path: str | os.PathLike) -> dict[str, Any]:
    """The `extra` facts a rung checkpoint was saved with (dataset, training time)."""
    return read_json(Path(path) / CONFIG_FILE, "rung config").get("extra", {})


def read_rung_config(path: str | os.PathLike) -> tuple[RungConfig, dict[str, Any]]:
    """A rung checkpoint's config and `extra`, without building the model."""
    path = Path(path)
    if not is_rung_checkpoint(path):
        raise FileNotFoundError(f"not a ladder rung checkpoint: {path / CONFIG_FILE} is missing")
    data = read_json(path / CONFIG_FILE, "rung config")
    extra = data.pop("extra", {})
    return RungConfig.from_dict(data), extra


def load_rung(path: str | os.PathLike) -> tuple[RungModel, Normalizer, dict[str, Any]]:
    path = Path(path)
    config, extra = read_rung_config(path)
    model = RungModel(config)
    model.load_state_dict(load_file(str(path / WEIGHTS_FILE)))
    model.eval()
    return model, Normalizer.load(path / NORMALIZATION_FILE), extra


# ------------------------------------------------------------------ eval-harness policy
class RungPolicy(SeededPolicy):
    """A trained rung behind the one policy interface (core.policy); it reads the
    simulator's privileged observation["sim"] (the task, and rung 0's object poses)."""

    policy_type = "ladder"

    def __init__(self, path: str | os.PathLike, pose_noise: float = 0.0, yaw_noise: float = 0.0):
        """`pose_noise` (m) / `yaw_noise` (rad): std of Gaussian noise on the privileged rung's
        true object positions / yaws at each call (rung 0 with a localizer's error: how much
        of a policy's failure such an error explains), drawn from the call's seed."""
        if not (np.isfinite(pose_noise) and np.isfinite(yaw_noise) and pose_noise >= 0 and yaw_noise >= 0):
            raise ValueError(f"pose_noise and yaw_noise must be >= 0, got {pose_noise}, {yaw_noise}")
        self.pose_noise, self.yaw_noise = float(pose_noise), float(yaw_noise)
        self.noise = np.random.default_rng(0)
        self.model, self.normalizer, _ = load_rung(path)
        self.name = f"ladder-{self.model.config.rung}"
        self.image_encoder = None
        if self.model.config.image_tokens:
            from intentionvla.model.vision import pretrained_mobilenet_v2

            self.image_encoder = pretrained_mobilenet_v2()
        self.camera = self.model.config.camera if self.image_encoder is not None else None
        self.reset(0)

    def condition(self, obs: dict[str, Any], info: dict[str, Any], image: torch.Tensor | None = None) -> np.ndarray:
        """(F,) raw condition of the current step (a localizing rung estimates the poses from `image`)."""
        config = self.model.config
        if config.localizes:
            onehot = torch.from_numpy(task_onehot(info["task"], config.tasks))[None]  # the selector
            state = np.asarray(obs["state"], dtype=np.float32)
            env_state = self.model.localizer.predict(image, torch.from_numpy(state)[None], onehot)[0].numpy()
            return privileged_condition(state, env_state, info["task"], config.tasks)
        if "environment_state" not in info:
            raise ValueError("the privileged rung needs info['environment_state'] (IntentionSimEnv provides it)")
        env_state = self.perturbed(np.asarray(info["environment_state"], dtype=np.float64))
        return privileged_condition(obs["state"], env_state, info["task"], self.model.config.tasks)

    def perturbed(self, env_state: np.ndarray) -> np.ndarray:
        """True poses (10,) (model.object_poses.ENV_STATE_NAMES) + this call's noise."""
        if not (self.pose_noise or self.yaw_noise):
            return env_state
        out = env_state.copy()
        for offset in (0, 5):  # target, placement: x, y, z, cos 2yaw, sin 2yaw
            out[offset:offset + 3] += self.noise.normal(0.0, self.pose_noise, 3)
            two_yaw = np.arctan2(out[offset + 4], out[offset + 3]) + 2 * self.noise.normal(0.0, self.yaw_noise)
            out[offset + 3], out[offset + 4] = np.cos(two_yaw), np.sin(two_yaw)
        return out

    @torch.no_grad()
    def infer(self, observation: dict[str, Any]) -> dict[str, Any]:
        seed = self.next_seed(observation)
        generator = torch.Generator().manual_seed(seed)
        self.noise = np.random.default_rng(seed)  # pose noise (if any) of this call
        info = observation.get("sim")
        if info is None:
            raise ValueError(f"the {self.model.config.rung} rung reads the simulator's info (observation['sim'])")
        obs = {"state": np.asarray(observation["state"], dtype=np.float32)}
        image = None
        if self.image_encoder is not None:
            if observation.get("image") is None:
                raise ValueError(f"the {self.model.config.rung} rung reads camera {self.camera!r}: pass its "
                                 f"frame as observation['image']")
            image = image_tokens(self.image_encoder, np.asarray(observation["image"])[None],
                                 self.model.config.vision_layer, self.model.config.refined)  # (1, T, C)
        cond = self.normalizer.normalize("condition", self.condition(obs, info, image))
        normalized = self.model.sample(torch.from_numpy(np.asarray(cond, dtype=np.float32))[None], generator)
        actions = np.asarray(self.normalizer.unnormalize("action", normalized[0].numpy()), dtype=np.float32)
        if self.model.config.expert.binary_gripper:
            actions = snap_gripper(actions)
        if not np.isfinite(actions).all():
            raise FloatingPointError("the rung produced non-finite actions")
        if self.model.config.expert.action_space == "relative":
            return {**target_reply(world_targets(actions, obs["state"][:3]), obs["state"][:3]), "reasoning": ""}
        return {"actions": actions, "reasoning": ""}
