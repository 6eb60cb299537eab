"""Training data for both stages, with a deterministic, resumable sample order.

- `SampleOrder`: epoch `e` is a permutation (or, with mixing weights, a weighted draw)
  seeded by `(seed, e)`; a run's whole data state is one integer, the global position.
  `global_batch(position, size)` gives the same indices whatever the world size, and
  `rank_slice` splits them across DDP ranks.
- `FormatBatches`: the same interface, every global batch of one format (less padding).
- `Stage1Dataset`: stage-1 samples (intention / spatial / compact chat turns) with the
  frame image; per-format mixing weights.
- `Stage2Dataset`: per frame the image, instruction, reasoning text for the policy type
  and the normalized action chunk of H future actions.
- Frame access goes through a small `FrameSource` protocol: `LeRobotFrames` reads a
  LeRobot v3.0 dataset, `InMemoryFrames` serves arrays (tests, benchmarks).
"""
from __future__ import annotations

import json
from collections import OrderedDict
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import numpy as np

from intentionvla.core.policy_types import get_policy_type
from intentionvla.core.prompts import PROMPTS
from intentionvla.core.schema import CAMERA
from intentionvla.model.action_space import check_action_space, chunk_targets

STAGE1_KINDS = tuple(PROMPTS)  # every reasoning format stage 1 can train (core.prompts)


# ------------------------------------------------------------------- sample order


class SampleOrder:
    """Deterministic infinite stream of sample indices over `num_samples` items.

    Without weights each epoch is a fresh permutation; with weights (one per sample,
    need not sum to 1) each epoch is `num_samples` draws with replacement.
    """

    def __init__(self, num_samples: int, seed: int, weights: np.ndarray | None = None):
        if num_samples <= 0:
            raise ValueError("the training set is empty: no samples to draw from")
        self.num_samples, self.seed = num_samples, int(seed)
        self.p = None
        if weights is not None:
            weights = np.asarray(weights, dtype=np.float64)
            if weights.shape != (num_samples,) or (weights < 0).any() or weights.sum() <= 0:
                raise ValueError("sample weights must be non-negative, one per sample, not all 0")
            self.p = weights / weights.sum()
        self._cached: tuple[int, np.ndarray] | None = None

    def epoch(self, e: int) -> np.ndarray:
        """Indices of epoch `e`: (num_samples,) int64."""
        if self._cached is None or self._cached[0] != e:
            rng = np.random.default_rng([self.seed, e])
            if self.p is None:
                order = rng.permutation(self.num_samples)
            else:
                order = rng.choice(self.num_samples, size=self.num_samples, p=self.p)
            self._cached = (e, order.astype(np.int64))
        return self._cached[1]

    def global_batch(self, position: int, size: int) -> np.ndarray:
        """Indices at stream positions [position, position + size): (size,) int64."""
        out = []
        while len(out) < size:
            e, offset = divmod(position + len(out), self.num_samples)
            take = min(size - len(out), self.num_samples - offset)
            out.extend(self.epoch(e)[offset : offset + take].tolist())
        return np.asarray(out, dtype=np.int64)


class FormatBatches:
    """Deterministic stream of global batches that each hold one group (a stage-1 format):
    batch `s` is group g with probability `shares[g]` (a draw seeded by `seed`), and takes
    the next `batch_size` indices of g's own `SampleOrder`. Same interface as SampleOrder
    (`global_batch(position, size)`), for positions at batch boundaries only."""

    def __init__(self, groups: np.ndarray, shares: Mapping[int, float], batch_size: int, seed: int):
        groups = np.asarray(groups)
        self.batch_size, self.seed = int(batch_size), int(seed)
        keys = sorted(g for g, w in shares.items() if w > 0)
        if not keys:
            raise ValueError("every group has share 0: no batch to draw")
        self.members = {g: np.flatnonzero(groups == g) for g in keys}
        empty = [g for g, m in self.members.items() if not len(m)]
        if empty:
            raise ValueError(f"groups {empty} have a share but no samples")
        self.keys = keys
        self.cdf = np.cumsum([shares[g] for g in keys]) / sum(shares[g] for g in keys)
        self.orders = {g: SampleOrder(len(m), self.seed + 1 + i) for i, (g, m) in enumerate(self.members.items())}
        self._draws = np.zeros(0, dtype=np.int64)  # group index of batches 0, 1, ...

    def _groups_upto(self, n: int) -> np.ndarray:
        if len(self._draws) < n:  # the stream's first n draws do not depend on n
            size = max(n, 2 * len(self._draws), 1024)
            u = np.random.default_rng([self.seed, 0xF0]).random(size)
            self._draws = np.minimum(np.searchsorted(self.cdf, u, side="right"), len(self.keys) - 1)
        return self._draws[:n]

    def global_batch(self, position: int, size: int) -> np.ndarray:
        """Indices of the batch at stream position `position` (a multiple of batch_size): (size,) int64."""
        if size != self.batch_size or position % size:
            raise ValueError(f"format batches are whole batches of {self.batch_size}: got position {position}, "
                             f"size {size}")
        step = position // size
        drawn = self._groups_upto(step + 1)
        k = int(drawn[step])
        group = self.keys[k]
        earlier = int((drawn[:step] == k).sum())  # batches of this group before this one
        local = self.orders[group].global_batch(earlier * size, size)
        return self.members[group][local]


def rank_slice(indices: np.ndarray, rank: int, world_size: int) -> np.ndarray:
    """This rank's share of a global batch (contiguous, equal sizes)."""
    if len(indices) % world_size:
        raise ValueError(
            f"global batch {len(indices)} is not divisible by the number of processes {world_size}"
        )
    per = len(indices) // world_size
    return indices[rank * per : (rank + 1) * per]


# ------------------------------------------------------------------- frame access


class FrameSource(Protocol):
    def episodes(self) -> list[int]: ...
    def num_frames(self, episode: int) -> int: ...
    def image(self, episode: int, frame: int) -> np.ndarray: ...  # (H, W, 3) uint8
    def instruction(self, episode: int) -> str: ...
    def actions(self, episode: int) -> np.ndarray: ...  # (T, 7) float32
    def states(self, episode: int) -> np.ndarray: ...  # (T, 7) float32


class InMemoryFrames:
    """A `FrameSource` over arrays: images {e: (T,H,W,3) uint8}, actions / states {e: (T,7)}."""

    def __init__(self, images: Mapping[int, np.ndarray], actions: Mapping[int, np.ndarray],
                 instructions: Mapping[int, str], states: Mapping[int, np.ndarray] | None = None):
        if set(images) != set(actions) or set(images) != set(instructions):
            raise ValueError("images, actions and instructions must cover the same episodes")
        for e in images:
            if len(images[e]) != len(actions[e]):
                raise ValueError(f"episode {e}: {len(images[e])} images but {len(actions[e])} actions")
        self._images, self._actions, self._instructions = images, actions, instructions
        self._states = states

    def episodes(self) -> list[int]:
        return sorted(self._images)

    def num_frames(self, episode: int) -> int:
        return len(self._actions[episode])

    def image(self, episode: int, frame: int) -> np.ndarray:
        return self._images[episode][frame]

    def instruction(self, episode: int) -> str:
        return self._instructions[episode]

    def actions(self, episode: int) -> np.ndarray:
        return np.asarray(self._actions[episode], dtype=np.float32)

    def states(self, episode: int) -> np.ndarray:
        if self._states is None:
            raise ValueError("this in-memory dataset has no states")
        return np.asarray(self._states[episode], dtype=np.float32)


POSE_LABEL_SOURCES = ("annotation", "environment_state")


class LeRobotFrames:
    """A `FrameSource` over a LeRobot v3.0 dataset; decoded episode videos are kept in
    an LRU of at most `cache_bytes` of frames (decoding a whole episode once is much
    cheaper than seeking frame by frame; the default holds about 28,000 224x224 frames,
    so a dataset of that size is decoded once, not once per visit)."""

    def __init__(self, root: str | Path, camera: str = CAMERA, cache_bytes: int = 4 << 30):
        from intentionvla.data.lerobot_v3 import LeRobotV3Dataset

        self.dataset = LeRobotV3Dataset(root)
        key = camera if camera.startswith("observation.images.") else f"observation.images.{camera}"
        keys = list(self.dataset.camera_keys)
        if key not in keys and camera not in keys:
            raise ValueError(f"camera {camera!r} not in dataset {root} (has {keys})")
        self.camera = key if key in keys else camera
        self._videos: OrderedDict[int, np.ndarray] = OrderedDict()
        self._frames: dict[int, dict[str, np.ndarray]] = {}
        self._meta: dict[int, dict] = {}
        self.cache_bytes, self._cached_bytes = cache_bytes, 0

    @property
    def root(self) -> Path:
        return Path(self.dataset.root)

    def episodes(self) -> list[int]:
        return list(range(self.dataset.num_episodes))

    def _episode_frames(self, episode: int) -> dict[str, np.ndarray]:
        if episode not in self._frames:
            self._frames[episode] = self.dataset.episode_frames(episode)
        return self._frames[episode]

    def scene_objects(self, episode: int) -> list[str]:
        """The catalog names of every object in the episode's scene (sim record's meta)."""
        return list(self._episode_meta(episode).get("object_names") or ())

    def _episode_meta(self, episode: int) -> dict:
        if episode not in self._meta:
            self._meta[episode] = self.dataset.episode_meta(episode)
        return self._meta[episode]

    def num_frames(self, episode: int) -> int:
        return len(self._episode_frames(episode)["action"])

    def image(self, episode: int, frame: int) -> np.ndarray:
        if episode in self._videos:
            self._videos.move_to_end(episode)
        else:
            self._videos[episode] = video = self.dataset.episode_video(episode, self.camera)
            self._cached_bytes += video.nbytes
            while self._cached_bytes > self.cache_bytes and len(self._videos) > 1:
                self._cached_bytes -= self._videos.popitem(last=False)[1].nbytes
        return self._videos[episode][frame]

    def instruction(self, episode: int) -> str:
        return str(self._episode_meta(episode)["instruction"])

    def actions(self, episode: int) -> np.ndarray:
        return np.asarray(self._episode_frames(episode)["action"], dtype=np.float32)

    def states(self, episode: int) -> np.ndarray:
        return np.asarray(self._episode_frames(episode)["observation.state"], dtype=np.float32)

    def environment_states(self, episode: int) -> np.ndarray:
        """(T, 10) float32 true object poses (model.object_poses layout), a clear error without them."""
        from intentionvla.model.object_poses import ENV_STATE_KEY, check_env_state_names

        feature = self.dataset.features.get(ENV_STATE_KEY)
        if feature is None:
            raise ValueError(f"{self.dataset.root} has no {ENV_STATE_KEY} (true object poses), which object_poses "
                             f"learns from; record the dataset with `intentionvla sim record`")
        check_env_state_names(feature.get("names"), str(self.dataset.root))
        return np.asarray(self._episode_frames(episode)[ENV_STATE_KEY], dtype=np.float32)

    def object_pose_labels(self, episode: int, source: str) -> np.ndarray:
        """(T, 10) float32 object poses (model.object_poses layout) a pose head learns from:
        POSE_LABEL_SOURCES "annotation" (the sidecar's, from the robot state: any dataset) or
        "environment_state" (the simulator's true poses)."""
        if source == "environment_state":
            return self.environment_states(episode)
        if source != "annotation":
            raise ValueError(f"pose labels must come from one of {POSE_LABEL_SOURCES}, got {source!r}")
        if not hasattr(self, "_annotated_poses"):
            from intentionvla.annotate.formats import annotated_object_poses

            self._annotated_poses = annotated_object_poses(self.root)
        poses = self._annotated_poses.get(episode)
        if poses is None or len(poses) != self.num_frames(episode):
            raise ValueError(f"the reasoning sidecar of {self.root} does not cover episode {episode}: re-run "
                             f"`intentionvla annotate {self.root}`")
        if not np.isfinite(poses).all():
            raise ValueError(f"episode {episode} of {self.root} has no grasp and release the object poses can be read "
                             f"from (the sidecar's object_poses are NaN): the pose head learns from demonstrations "
                             f"that carry the target to its place")
        return poses

    def calibration(self) -> dict:
        """The camera's calibration, the same in every episode (model.object_poses.fixed_calibration)."""
        from intentionvla.model.object_poses import fixed_calibration

        name = self.camera.removeprefix("observation.images.")
        return fixed_calibration((self._episode_meta(e) for e in self.episodes()), name, str(self.dataset.root))


# ------------------------------------------------------------------------ stage 1


@dataclass(frozen=True)
class ChatExample:
    """One stage-1 training turn: the model sees image + prompt and learns `target`."""

    image: np.ndarray  # (H, W, 3) uint8
    prompt: str
    target: str
    kind: str
    key: tuple[int, int]  # (episode_index, frame_index)
    open_ended: bool = False  # the target is a text's first words: its end is not trained


def parse_format_weights(spec: str | Mapping[str, float] | None) -> dict[str, float]:
    """'intention=1,spatial=1,compact=2' (or a dict) -> {kind: weight}; default all 1."""
    weights = dict.fromkeys(STAGE1_KINDS, 1.0)
    if not spec:
        return weights
    items = spec.items() if isinstance(spec, Mapping) else (
        part.split("=", 1) if "=" in part else (part, "")
        for part in (p.strip() for p in spec.split(",")) if part
    )
    for kind, value in items:
        if kind not in STAGE1_KINDS:
            raise ValueError(f"unknown stage-1 format {kind!r} in format weights (known: {STAGE1_KINDS})")
        try:
            weights[kind] = float(value)
        except (TypeError, ValueError):
            raise ValueError(f"format weight for {kind!r} must be a number, got {value!r}") from None
        if weights[kind] < 0:
            raise ValueError(f"format weight for {kind!r} must be >= 0, got {value}")
    return weights


class Stage1Dataset:
    """Stage-1 samples (anything with episode_index, frame_index, kind, prompt, target,
    e.g. `annotate.formats.Stage1Sample`) joined with their frame images."""

    def __init__(self, samples: Sequence, frames: FrameSource,
                 format_weights: Mapping[str, float] | None = None):
        if not samples:
            raise ValueError("no stage-1 samples (were all formats dropped, or is the "
                             "dataset not annotated? run `intentionvla annotate` first)")
        self.samples, self.frames = list(samples), frames
        self.format_weights = dict(format_weights or parse_format_weights(None))
        unknown = {s.kind for s in self.samples} - set(STAGE1_KINDS)
        if unknown:
            raise ValueError(f"unknown stage-1 sample kinds {sorted(unknown)}")

    @classmethod
    def from_dataset(cls, root: str | Path, policy_type: str = "intentionvla", drop: Sequence[str] = (),
                     format_weights: Mapping[str, float] | None = None,
                     camera: str = CAMERA, counterfactual_pairs: float = 0.0, seed: int = 0) -> "Stage1Dataset":
        """Read `<root>` (LeRobot v3.0) and its reasoning annotations: the policy type's
        stage-1 formats (core.policy_types; minus `drop`), and with `counterfactual_pairs`
        > 0 that share of extra compact samples naming another pair of the scene
        (annotate.formats.counterfactual_pairs; a policy whose compact reasoning leads with its pair)."""
        from intentionvla.annotate.formats import counterfactual_pairs as counterfactuals
        from intentionvla.annotate.formats import render_stage1_samples

        formats = get_policy_type(policy_type).stage1_formats
        samples = render_stage1_samples(root, drop=tuple(drop), formats=formats)
        if counterfactual_pairs and "compact" in formats and "compact" not in drop:
            samples += counterfactuals(root, counterfactual_pairs, seed)
        return cls(samples, LeRobotFrames(root, camera), format_weights)

    def __len__(self) -> int:
        return len(self.samples)

    def __getitem__(self, index: int) -> ChatExample:
        s = self.samples[index]
        return ChatExample(self.frames.image(s.episode_index, s.frame_index), s.prompt, s.target,
                           s.kind, (int(s.episode_index), int(s.frame_index)), getattr(s, "open_ended", False))

    def sample_weights(self) -> np.ndarray | None:
        """Per-sample draw weights giving each format its share of the mix
        (weight_kind spread evenly over that kind's samples); None = uniform."""
        counts = dict.fromkeys(STAGE1_KINDS, 0)
        for s in self.samples:
            counts[s.kind] += 1
        present = {k for k, c in counts.items() if c}
        if len({self.format_weights[k] for k in present}) == 1 and len(
            {counts[k] for k in present}
        ) == 1:
            return None  # equal weights and equal counts: a plain permutation
        w = np.array([self.format_weights[s.kind] / counts[s.kind] for s in self.samples])
        if w.sum() <= 0:
            raise ValueError("all remaining stage-1 formats have weight 0")
        return w

    def format_batches(self, batch_size: int, seed: int) -> FormatBatches:
        """Batches of one format each, every format drawn with its weight as its share."""
        kinds = sorted({s.kind for s in self.samples})
        groups = np.array([kinds.index(s.kind) for s in self.samples])
        return FormatBatches(groups, {i: self.format_weights[k] for i, k in enumerate(kinds)}, batch_size, seed)

    def texts(self) -> list[str]:
        """Every prompt and target (for training the tiny preset's tokenizer)."""
        return [t for s in self.samples for t in (s.prompt, s.target)]


# ------------------------------------------------------------------------ stage 2


@dataclass(frozen=True)
class ActionExample:
    """One stage-2 training frame."""

    image: np.ndarray  # (H, W, 3) uint8
    instruction: str
    reasoning: str | None  # None for action-only
    actions: np.ndarray  # (H_chunk, 7) float32, normalized
    key: tuple[int, int]
    state: np.ndarray | None = None  # (7,) float32, normalized; only with use_state


class Stage2Dataset:
    """Every frame of every episode that has reasoning (or all frames for action-only), or
    every `frame_stride`-th frame of each episode (its frames 0, k, 2k, ...)."""

    def __init__(self, frames: FrameSource, reasoning: Mapping[tuple[int, int], str] | None,
                 horizon: int, normalizer, policy_type: str = "intentionvla", use_state: bool = False,
                 action_space: str = "delta", frame_stride: int = 1):
        """`normalizer`: the policy's (`model.Normalizer`, features "action" [and "state"]);
        `reasoning` maps (episode, frame) -> text, None for action-only; `action_space` says
        what a chunk step means (model.action_space); `frame_stride` k keeps each episode's
        frames 0, k, 2k, ... (neighbouring frames at 10 Hz are near-duplicates: a stride
        halves the stage-2 caches' cost where the budget is tight)."""
        if (reasoning is None) != (not get_policy_type(policy_type).uses_reasoning):
            raise ValueError(f"policy_type {policy_type!r} "
                             + ("needs reasoning text" if reasoning is None else "takes no reasoning"))
        if horizon < 1:
            raise ValueError(f"action horizon must be >= 1, got {horizon}")
        if frame_stride < 1:
            raise ValueError(f"frame_stride must be >= 1, got {frame_stride}")
        self.frames, self.reasoning, self.horizon = frames, reasoning, horizon
        self.normalizer, self.policy_type, self.use_state = normalizer, policy_type, use_state
        self.action_space = check_action_space(action_space)
        self.keys = [
            (e, i) for e in frames.episodes() for i in range(0, frames.num_frames(e), frame_stride)
            if reasoning is None or (e, i) in reasoning
        ]
        if not self.keys:
            raise ValueError("no stage-2 frames: the reasoning annotations match no frame of the "
                             "dataset (run `intentionvla annotate` on this dataset)")
        self._chunks: dict[int, np.ndarray] = {}  # episode -> (T, H, 7) raw chunks
        self._states: dict[int, np.ndarray] = {}

    @classmethod
    def from_dataset(cls, root: str | Path, policy_type: str, horizon: int, normalizer,
                     camera: str = CAMERA, use_state: bool = False, action_space: str = "delta",
                     frame_stride: int = 1) -> "Stage2Dataset":
        from intentionvla.annotate.formats import reasoning_for

        kind = get_policy_type(policy_type).reasoning  # what precedes the queries
        reasoning = reasoning_for(root, kind) if kind else None
        return cls(LeRobotFrames(root, camera), reasoning, horizon, normalizer, policy_type, use_state, action_space,
                   frame_stride)

    def __len__(self) -> int:
        return len(self.keys)

    def chunk(self, index: int) -> np.ndarray:
        """Normalized action chunk of sample `index`: (horizon, 7) float32."""
        e, i = self.keys[index]
        if e not in self._chunks:
            positions = self.frames.states(e)[:, :3] if self.action_space == "relative" else None
            self._chunks[e] = chunk_targets(self.frames.actions(e), positions, self.horizon, self.action_space)
        return np.asarray(self.normalizer.normalize("action", self._chunks[e][i]), dtype=np.float32)

    def state(self, index: int) -> np.ndarray | None:
        """Normalized state (7,) of sample `index`, None unless use_state."""
        if not self.use_state:
            return None
        e, i = self.keys[index]
        if e not in self._states:
            self._states[e] = self.frames.states(e)
        return np.asarray(self.normalizer.normalize("state", self._states[e][i]), dtype=np.float32)

    def __getitem__(self, index: int) -> ActionExample:
        e, i = self.keys[index]
        text = None if self.reasoning is None else self.reasoning[(e, i)]
        return ActionExample(self.frames.image(e, i), self.frames.instruction(e), text,
                             self.chunk(index), (e, i), self.state(index))


def dataset_fingerprint(root: str | Path) -> dict:
    """Cheap identity of a dataset on disk (for cache validity): info.json totals and
    the annotation file's size/mtime."""
    root = Path(root)
    info = root / "meta" / "info.json"
    ann = root / "annotations" / "reasoning.parquet"
    fp = {"root": str(root.resolve())}
    if info.is_file():
        meta = json.loads(info.read_text())
        fp.update({k: meta.get(k) for k in ("total_episodes", "total_frames")})
    if ann.is_file():
        st = ann.stat()
        fp["annotations"] = [st.st_size, st.st_mtime_ns]
    return fp
