"""Motion module: delta-action tokens and compact reasoning.

Delta-action tokens: each of the 6 end-effector pose-delta dimensions
(dx, dy, dz, droll, dpitch, dyaw) is discretized into 16 bins whose edges are quantiles of
the dataset's deltas; a token decodes to its bin centre.

Compact reasoning: ``move <direction> to <object>`` (or ``stay at <object>`` when the
end effector does not move; the grammar: `intentionvla.core.grammar`). Direction axes are those of the robot base frame
(REP-103: +x forward, away from the base; +y left; +z up). The world frame of our
simulator is the base frame; for another robot pass ``base_rotation`` (world -> base).
The object follows task progress (:func:`gripper_signal`): before the first grasp the
target object, while grasped and after release the placement goal.

Object poses in hindsight (:func:`hindsight_poses`): what the demonstration itself says
about where its two objects are, from the robot state alone. The gripper site's pose when
the last grasp closes is the target's grasp pose (the target rests there until then, then
moves with the gripper, then rests where it was released); its pose at the release is
where the placement takes it. Laid out as model.object_poses.ENV_STATE_NAMES (x, y, z and
the doubled yaw's cos / sin per object), so a pose head learns from any dataset with
robot state and a gripper signal, the simulator's true poses not needed.
"""
from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass

import numpy as np

from intentionvla.core.grammar import AXIS_WORDS, compact_text

N_BINS = 16
DELTA_DIMS = 6  # dx, dy, dz, droll, dpitch, dyaw


@dataclass(frozen=True)
class DeltaBins:
    """Per-dimension bin edges: ``edges`` (D, N_BINS + 1), strictly increasing."""

    edges: np.ndarray

    @classmethod
    def fit(cls, deltas: np.ndarray, n_bins: int = N_BINS) -> "DeltaBins":
        """Quantile edges from ``deltas`` (N, D). Constant dimensions get a tiny symmetric
        range so every dimension keeps ``n_bins`` distinct bins."""
        deltas = np.asarray(deltas, dtype=np.float64)
        if deltas.ndim != 2 or len(deltas) == 0:
            raise ValueError(f"deltas must be a non-empty (N, D) array, got shape {deltas.shape}")
        if not np.isfinite(deltas).all():
            raise ValueError("deltas contain NaN or inf")
        edges = np.quantile(deltas, np.linspace(0.0, 1.0, n_bins + 1), axis=0).T  # (D, n+1)
        for d in range(edges.shape[0]):
            lo, hi = edges[d, 0], edges[d, -1]
            span = max(hi - lo, 1e-6)
            # Repeated quantiles (e.g. many exact zeros): fall back to a uniform grid so the
            # edges stay strictly increasing and every bin has a well-defined centre.
            if np.any(np.diff(edges[d]) <= span * 1e-6):
                centre = 0.5 * (lo + hi)
                edges[d] = centre + np.linspace(-span / 2, span / 2, n_bins + 1)
        return cls(edges=edges.astype(np.float64))

    @property
    def n_bins(self) -> int:
        return self.edges.shape[1] - 1

    @property
    def centres(self) -> np.ndarray:
        """(D, n_bins) bin centres."""
        return 0.5 * (self.edges[:, 1:] + self.edges[:, :-1])

    def encode(self, deltas: np.ndarray) -> np.ndarray:
        """(N, D) float -> (N, D) int64 tokens in [0, n_bins); values outside the fitted
        range fall into the first / last bin."""
        deltas = np.asarray(deltas, dtype=np.float64)
        if deltas.shape[-1] != self.edges.shape[0]:
            raise ValueError(f"expected {self.edges.shape[0]} delta dims, got {deltas.shape[-1]}")
        tokens = np.empty(deltas.shape, dtype=np.int64)
        for d in range(self.edges.shape[0]):
            tokens[..., d] = np.searchsorted(self.edges[d, 1:-1], deltas[..., d], side="right")
        return tokens

    def decode(self, tokens: np.ndarray) -> np.ndarray:
        """(N, D) int tokens -> (N, D) bin centres."""
        tokens = np.asarray(tokens)
        if tokens.min(initial=0) < 0 or tokens.max(initial=0) >= self.n_bins:
            raise ValueError(f"tokens must lie in [0, {self.n_bins})")
        centres = self.centres
        return np.stack([centres[d][tokens[..., d]] for d in range(centres.shape[0])], axis=-1)

    def to_json(self) -> dict:
        return {"n_bins": self.n_bins, "edges": self.edges.tolist()}

    @classmethod
    def from_json(cls, obj: dict) -> "DeltaBins":
        edges = np.asarray(obj["edges"], dtype=np.float64)
        if edges.ndim != 2 or np.any(np.diff(edges, axis=1) <= 0):
            raise ValueError("bin edges must be a (D, n_bins + 1) array, strictly increasing")
        return cls(edges=edges)

    def fingerprint(self) -> str:
        return hashlib.sha256(json.dumps(self.to_json()).encode()).hexdigest()[:16]


def wrap_angle(a: np.ndarray) -> np.ndarray:
    """Wrap radians to [-pi, pi)."""
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def episode_deltas(state: np.ndarray, action: np.ndarray | None = None) -> np.ndarray:
    """Pose deltas (T, 6) of one episode: the commanded action deltas when the dataset's
    action is an end-effector delta (7+ dims), else the state's frame-to-frame change
    (last frame repeats zero motion). Angles wrapped to [-pi, pi)."""
    if action is not None and action.ndim == 2 and action.shape[1] >= DELTA_DIMS + 1:
        deltas = np.asarray(action[:, :DELTA_DIMS], dtype=np.float64).copy()
    else:
        pose = np.asarray(state[:, :DELTA_DIMS], dtype=np.float64)
        deltas = np.zeros_like(pose)
        deltas[:-1] = pose[1:] - pose[:-1]
    deltas[:, 3:] = wrap_angle(deltas[:, 3:])
    return deltas


def direction_phrase(displacement: np.ndarray, dead_zone: float = 0.01, ratio: float = 0.4) -> str:
    """Words for a base-frame displacement (3,) in metres, e.g. "forward left".

    An axis is named when its magnitude exceeds ``dead_zone`` and ``ratio`` times the
    largest component (so a mostly-forward motion with a little drift reads "forward").
    Empty string: no significant motion."""
    d = np.asarray(displacement, dtype=np.float64)
    biggest = np.abs(d).max()
    words = []
    for axis, (pos, neg) in enumerate(AXIS_WORDS):
        if abs(d[axis]) >= dead_zone and abs(d[axis]) >= ratio * biggest:
            words.append(pos if d[axis] > 0 else neg)
    return " ".join(words)


def gripper_signal(state: np.ndarray, action: np.ndarray | None = None) -> np.ndarray:
    """(T,) gripper opening used for task progress: the commanded opening
    (``action[:, 6]``, 1 = open) when the action carries one, else the measured opening
    ``state[:, 6]``. The command is the cleaner signal: fingers closed on an object stay
    partly open."""
    if action is not None and action.ndim == 2 and action.shape[1] >= DELTA_DIMS + 1:
        return np.asarray(action[:, DELTA_DIMS], dtype=np.float64)
    return np.asarray(state[:, DELTA_DIMS], dtype=np.float64)


def grasp_phases(gripper: np.ndarray, closed_below: float = 0.5) -> np.ndarray:
    """(T,) gripper opening (1 = open) -> (T,) bool "already grasped" (True from the first
    closing on; a later release keeps the placement goal as the object)."""
    closed = np.asarray(gripper, dtype=np.float64) < closed_below
    return np.maximum.accumulate(closed)


def _pose_row(state: np.ndarray) -> np.ndarray:
    """(..., 7) end-effector state -> (..., 5) x, y, z, cos 2yaw, sin 2yaw."""
    yaw = 2.0 * np.asarray(state[..., 5], dtype=np.float64)
    return np.concatenate([state[..., :3], np.cos(yaw)[..., None], np.sin(yaw)[..., None]], axis=-1)


def hindsight_poses(state: np.ndarray, gripper: np.ndarray, closed_below: float = 0.5,
                    min_grasp: int = 3) -> np.ndarray:
    """(T, 7) end-effector state + (T,) gripper opening (1 = open) -> (T, 10) float32 object
    poses (target then placement; the module doc). The last closed span of at least
    `min_grasp` frames is the carry (an earlier, missed closing is not): the target's pose
    is the gripper's at the span's first frame before it, the gripper's own during it and
    the gripper's at the release after it; the placement's is the gripper's at the release.
    NaN where the episode does not tell: no carry at all, or no release (the placement)."""
    state = np.asarray(state, dtype=np.float64)
    closed = np.asarray(gripper, dtype=np.float64) < closed_below
    out = np.full((len(state), 10), np.nan)
    spans, start = [], None
    for t, c in enumerate([*closed, False]):
        if c and start is None:
            start = t
        elif not c and start is not None:
            spans.append((start, t))  # [grasp, release)
            start = None
    spans = [(a, b) for a, b in spans if b - a >= min_grasp]
    if not spans:
        return out.astype(np.float32)
    grasp, release = spans[-1]
    rows = _pose_row(state)  # (T, 5)
    target = out[:, :5]
    target[:grasp] = rows[grasp]
    target[grasp:release] = rows[grasp:release]
    if release < len(state):
        target[release:] = rows[release]
        out[:, 5:] = rows[release]
    return out.astype(np.float32)


def compact_reasoning(
    position: np.ndarray,
    gripper: np.ndarray,
    target: str,
    placement: str,
    horizon: int = 5,
    dead_zone: float = 0.01,
    base_rotation: np.ndarray | None = None,
) -> tuple[list[str], np.ndarray]:
    """Compact reasoning per frame.

    position (T, 3) world-frame end-effector position; gripper (T,) opening in [0, 1].
    The direction at frame t is that of position[t + horizon] - position[t] (clamped to
    the episode end). Returns (texts [T], grasped (T,) bool)."""
    position = np.asarray(position, dtype=np.float64)
    if position.ndim != 2 or position.shape[1] != 3:
        raise ValueError(f"position must be (T, 3), got {position.shape}")
    if horizon < 1:
        raise ValueError("horizon must be >= 1")
    rot = np.eye(3) if base_rotation is None else np.asarray(base_rotation, dtype=np.float64)
    future = np.minimum(np.arange(len(position)) + horizon, len(position) - 1)
    displacement = (position[future] - position) @ rot.T  # (T, 3) in the base frame
    grasped = grasp_phases(gripper)
    texts = []
    for t in range(len(position)):
        obj = placement if grasped[t] else target
        texts.append(compact_text(direction_phrase(displacement[t], dead_zone), obj))
    return texts, grasped
