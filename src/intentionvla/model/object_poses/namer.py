"""The object_poses head's text namer (PolicyConfig.pose.namer "text"): which two kinds of
object an instruction asks for, read by a pretrained sentence encoder rather than by a
classifier over the VLM states of the training tasks, so that unseen wording and objects of
a kind seen only in grounding scenes can be named (docs/training.md, "Finding objects of a
kind").

    instruction --sentence encoder (frozen, model.object_poses.text_encoder)--> u (B, E)
    kinds K (V, E): each kind the mean embedding of the descriptions of its looks in training
    per slot s (0 target, 1 destination): logits (B, 2, V) = scale * u (I + W_s) K^T,
        the kinds a slot never takes in training masked out (a destination is a place)
    argmax -> the two kinds' indices (B, 2): what GroundedPoses tells its localizer

W starts at zero (the encoder's own similarity) and is fitted on the training instructions
(train.pose_head.fit_text_namer). Same layout as the head's `objects`: index v is kind v.
The image says which kinds it holds (KindPresence): each kind's logit gets the log of the
probability that the scene holds one, so a kind the instruction favours but the image does
not show gives way ("the pencil box on the hand" alone names the big pencil box; "clean the
dish" alone the hand, which the plate's scene does not hold), while a kind the instruction
names outright survives a doubtful presence (the transparent storage box: a look the
presence head never saw). A hard mask at p = 0.5 lost that box to the charger on 13 of 20
first frames.

    KindPresence: frozen pose maps (B, T, C) --conv, max over the map, linear--> (B, V)
        logits that the scene holds an object of each kind (trained on the frames' scenes)
"""
from __future__ import annotations

import math

import torch
from torch import nn
from torch.nn import functional as F

EMBEDDED_KEPT = 1024  # instructions whose embeddings a namer keeps (a server sees many; a rollout one)


class TextNamer(nn.Module):
    def __init__(self, kinds: int, dim: int) -> None:
        super().__init__()
        self.weight = nn.Parameter(torch.zeros(2, dim, dim))  # per slot, W_s
        self.log_scale = nn.Parameter(torch.tensor(math.log(10.0)))
        self.register_buffer("kind_embeddings", torch.zeros(kinds, dim))  # (V, E) unit rows
        self.register_buffer("roles", torch.ones(2, kinds, dtype=torch.bool))  # (2, V) kinds each slot takes
        self._embedded: dict[str, torch.Tensor] = {}  # instruction -> (E,), for the closed loop's repeats

    @property
    def dim(self) -> int:
        return int(self.weight.shape[-1])

    @torch.no_grad()
    def set_kinds(self, embeddings: torch.Tensor, roles: torch.Tensor) -> None:
        """Kinds' embeddings (V, E) (normalized here) and the slots' kinds (2, V) bool."""
        if embeddings.shape != self.kind_embeddings.shape or roles.shape != self.roles.shape:
            raise ValueError(f"the namer holds {tuple(self.kind_embeddings.shape)} kind embeddings and "
                             f"{tuple(self.roles.shape)} roles, got {tuple(embeddings.shape)} and {tuple(roles.shape)}")
        if not roles.any(1).all():
            raise ValueError("every slot (target, destination) needs at least one kind it may name")
        self.kind_embeddings.copy_(F.normalize(embeddings.float(), dim=-1))
        self.roles.copy_(roles.bool())

    def logits(self, embedded: torch.Tensor) -> torch.Tensor:
        """Instruction embeddings (B, E) -> (B, 2, V) per slot, other slots' kinds at -inf."""
        projected = embedded[:, None] + torch.einsum("be,sef->bsf", embedded, self.weight)  # (B, 2, E)
        logits = self.log_scale.exp() * torch.einsum("bsf,vf->bsv", projected, self.kind_embeddings)
        return logits.masked_fill(~self.roles, float("-inf"))

    def loss(self, embedded: torch.Tensor, objects: torch.Tensor) -> torch.Tensor:
        """Embeddings (B, E) and the true kinds (B, 2) -> cross-entropy over each slot's kinds."""
        logits = self.logits(embedded)
        return F.cross_entropy(logits.reshape(-1, logits.shape[-1]), objects.reshape(-1))

    @torch.no_grad()
    def name(self, instructions: list[str], encoder, presence: torch.Tensor | None = None) -> torch.Tensor:
        """Instructions + a sentence encoder (texts -> (B, E)) [+ KindPresence's logits (B, V)]
        -> the two kinds' indices (B, 2): per slot the argmax of the text's logit plus the log
        of the probability that the image holds the kind."""
        new = [t for t in dict.fromkeys(instructions) if t not in self._embedded]
        if new:
            vectors = encoder(new).to(self.weight)
            if vectors.shape[-1] != self.dim:
                raise ValueError(f"this namer reads {self.dim}-wide sentence embeddings, the encoder writes "
                                 f"{vectors.shape[-1]} (PolicyConfig.pose.text_encoder)")
            if len(self._embedded) + len(new) > EMBEDDED_KEPT:
                self._embedded.clear()
            self._embedded.update(zip(new, vectors))
        logits = self.logits(torch.stack([self._embedded[t] for t in instructions]))  # (B, 2, V)
        if presence is not None:
            logits = logits + F.logsigmoid(presence.float())[:, None]
        return logits.argmax(-1)


class KindPresence(nn.Module):
    """Frozen pose maps (B, T, C) (T a square grid) -> (B, V) logits: is an object of kind v
    in the scene."""

    def __init__(self, channels: int, kinds: int, width: int = 64) -> None:
        super().__init__()
        self.conv = nn.Sequential(nn.Conv2d(channels, width, 3, padding=1), nn.GELU(),
                                  nn.Conv2d(width, width, 3, padding=1), nn.GELU())
        self.out = nn.Linear(width, kinds)

    def forward(self, maps: torch.Tensor) -> torch.Tensor:
        b, tokens, channels = maps.shape
        grid = int(round(tokens ** 0.5))
        x = self.conv(maps.float().transpose(1, 2).reshape(b, channels, grid, grid))  # (B, W, g, g)
        return self.out(x.amax((2, 3)))  # (B, V)

    def loss(self, maps: torch.Tensor, present: torch.Tensor) -> torch.Tensor:
        """maps + the true kinds in each scene (B, V) 0/1 -> binary cross-entropy."""
        return F.binary_cross_entropy_with_logits(self(maps), present.float())
