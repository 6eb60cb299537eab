"""The pose head's training side (model.object_poses): its stage-2 labels
(object_pose_labels, what train.stage2 trains it on), the text namer's and the presence
head's fits, and the localizer refined on the policy's own rollouts (DAgger for the pose head).

Stage 2 trains the localizer on the demonstrations' frames, where the gripper is always on
its way to, over, or holding the target. In closed loop the policy's arm is elsewhere (a
grasp a centimetre off, an empty closing, a re-grasp), and the estimates drift there: on
the static hand, a policy trained on five people's hands is 9 of 20 with its own estimates
and 16 of 20 with the true poses in their place. The simulator knows the true
poses of every frame, so the policy's own rollouts are labelled for free:

    eval.pose_frames.collect_pose_frames(...)
        the policy's rollouts, every k-th control step's frozen pose maps, state, true
        poses and objects -> one rollout-frames file (data.pose_frames)
    refine_localizer(LocalizerConfig)
        fine-tune only the localizer on the demonstrations' frames and those rollout frames
        (a share of each batch) -> a policy checkpoint, everything else unchanged

Collect on seeds and suites the evaluation does not use (the defaults: the in-distribution
suites at seed 1; eval uses seed 0).

The same refinement teaches the head kinds no task moves (docs/training.md, "Finding
objects of a kind"): with grounding frames (eval.pose_frames.collect_grounding_frames)
and `add_objects`, their kinds join the head's objects; with `namer` "text" the head gets a
text namer (model.object_poses.namer, fitted here: fit_namer on namer_examples) and a presence head
trained beside the localizer on every frame's scene (scene_labels). Stage 2 can give a
policy the same namer over its dataset's objects alone (`train stage2 --namer text`,
dataset_catalog: each object its own kind), with no grounding frames.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from intentionvla.core.run_config import command_line, resolved
from intentionvla.data.pose_frames import read_pose_frames

from .checkpointing import has_train_state
from .data import SampleOrder, Stage2Dataset, dataset_fingerprint
from .feature_cache import CACHE_DIR, build_or_load_pose_maps, checkpoint_fingerprint
from .loop import LoopConfig, LoopResult, begin_run, make_accelerator, one_writer, run_training


def object_pose_labels(dataset: Stage2Dataset, head, source: str = "annotation") -> tuple[dict[str, torch.Tensor], dict]:
    """The pose head's labels: per sample the raw state (S, 7), the objects' poses (S, 10) from
    `source` (Stage2Config.pose_labels), their image positions (S, 2, 2), the pose condition
    (S, 25) and the indices of the object and its destination among the head's objects
    (S, 2) (the annotation's); and the camera calibration."""
    from intentionvla.annotate.formats import episode_objects
    from intentionvla.model.object_poses import image_positions, pose_condition

    frames = dataset.frames
    if not hasattr(frames, "object_pose_labels"):
        raise ValueError("the pose head trains on a LeRobot dataset (its annotated object poses + camera "
                         "calibration); these frames have neither")
    calibration = frames.calibration()
    episodes = sorted({e for e, _ in dataset.keys})
    named = episode_objects(frames.root)
    objects = dict(zip(episodes, head.object_index([named[e] for e in episodes])))  # e -> (2,)
    per_episode = {}
    for e in episodes:
        state, env = frames.states(e), frames.object_pose_labels(e, source)
        per_episode[e] = (state, env, image_positions(env, calibration), pose_condition(state, env))
    rows = [[per_episode[e][k][i] for e, i in dataset.keys] for k in range(4)]
    labels = {name: torch.from_numpy(np.stack(r).astype(np.float32))
              for name, r in zip(("raw_state", "env_state", "pixels", "pose_condition"), rows)}
    labels["objects"] = torch.stack([objects[e] for e, _ in dataset.keys])
    return labels, calibration


def read_training_frames(path: str | Path, calibration: dict) -> tuple[dict[str, torch.Tensor], dict[str, Any]]:
    """A rollout-frames file (data.pose_frames) -> (its tensors + "pixels" (n, 2, 2), its
    summary), checked to be training data from the training data's camera."""
    from intentionvla.model.object_poses import image_positions

    tensors, summary, theirs = read_pose_frames(path)
    if summary.get("stand_ins"):
        raise ValueError(f"{path} labels {sorted(summary['stand_ins'])} as objects they are not (a diagnosis "
                         f"file, benchmarks/localizer_error.py): it is not training data")
    if not _same_camera(theirs, calibration):
        raise ValueError(f"{path} was recorded with another camera than the training dataset's")
    tensors["pixels"] = torch.from_numpy(image_positions(tensors["env_state"].numpy(), calibration).astype(np.float32))
    return tensors, summary


def indexed_by(tensors: dict[str, torch.Tensor], summary: dict[str, Any], objects: tuple[str, ...],
               path: str | Path) -> dict[str, torch.Tensor]:
    """A frames file's object indices (into its summary's objects) -> indices into the head's
    `objects`, or a clear error naming the objects the head cannot be told."""
    names = list(summary["objects"])
    unknown = [n for n in names if n not in objects]
    if unknown:
        raise ValueError(f"{path} names objects {unknown} this localizer cannot be told (its objects: "
                         f"{list(objects)}); add them with --add-objects")
    index = torch.tensor([objects.index(n) for n in names], dtype=torch.long)
    return {**tensors, "objects": index[tensors["objects"].long()]}


def object_table(summaries: list[dict[str, Any]]) -> dict[str, dict[str, str]]:
    """Object name in words -> {"kind", "description"}: the catalog the frames files carry
    (eval.pose_frames writes it; training reads no simulator)."""
    from intentionvla.core.grammar import humanize

    return {humanize(name): entry for summary in summaries for name, entry in summary.get("catalog", {}).items()}


def dataset_catalog(demos: Stage2Dataset) -> dict[str, Any]:
    """A dataset alone as a frames file's summary (its "catalog"), for a text namer fitted
    without grounding frames: every object of its scenes is its own kind, described by its
    name in words."""
    from intentionvla.annotate.formats import episode_objects
    from intentionvla.core.grammar import humanize

    episodes = sorted({e for e, _ in demos.keys})
    names = {n for e in episodes for n in demos.frames.scene_objects(e)}
    names |= {n for pair in episode_objects(demos.frames.root).values() for n in pair}
    return {"catalog": {n: {"kind": humanize(n), "description": humanize(n)} for n in sorted(names)}}


def demo_scene_labels(demos: Stage2Dataset, objects: tuple[str, ...], table: dict[str, dict[str, str]]
                      ) -> dict[str, torch.Tensor]:
    """scene_labels of every sample of `demos` (its episode's scene, sim record's meta)."""
    return scene_labels([demos.frames.scene_objects(e) for e, _ in demos.keys], objects, table)


def _entry(table: dict[str, dict[str, str]], name: str) -> dict[str, str]:
    from intentionvla.core.grammar import humanize

    entry = table.get(humanize(name))
    if entry is None:
        raise ValueError(f"object {name!r} is not in the frames files' catalog: the text namer learns kinds from "
                         f"grounding frames (collect them with `intentionvla train collect-grounding`)")
    return entry


def scene_labels(scenes: list[list[str]], objects: tuple[str, ...], table: dict[str, dict[str, str]]
                 ) -> dict[str, torch.Tensor]:
    """Per frame the names of its scene's objects ([] unknown) + the objects' catalog
    (object_table) -> "scene" (n, V) 0/1: which of the head's kinds it holds, and
    "scene_known" (n,) bool (KindPresence's labels)."""
    scene = torch.zeros(len(scenes), len(objects))
    for row, names in enumerate(scenes):
        for kind in {_entry(table, n)["kind"] for n in names} & set(objects):
            scene[row, objects.index(kind)] = 1.0
    return {"scene": scene, "scene_known": torch.tensor([bool(names) for names in scenes])}


def frame_scenes(summary: dict[str, Any], frames: int) -> list[list[str]]:
    """A frames file's per-frame scene objects (its grounding "episodes"; [] where unknown)."""
    scenes = [list(e["scene"]) for e in summary.get("episodes", ()) for _ in range(e.get("frames", 0))]
    return scenes if len(scenes) == frames else [[] for _ in range(frames)]


def namer_examples(demos: Stage2Dataset, summaries: list[dict[str, Any]]
                   ) -> tuple[list[str], list[tuple[str, str]], dict[str, list[str]]]:
    """What the text namer learns from: the demonstrations' and the grounding scenes'
    instructions, their two objects' kinds, and per kind the descriptions of its looks in
    training (from the frames files' catalog, object_table)."""
    from intentionvla.annotate.formats import episode_objects

    table = object_table(summaries)
    named = episode_objects(demos.frames.root)
    rows = [(demos.frames.instruction(e), named[e], tuple(_entry(table, n)["kind"] for n in named[e]))
            for e in sorted({e for e, _ in demos.keys})]
    rows += [(instruction, tuple(scene["looks"]), tuple(scene["objects"]))  # (instruction, objects, kinds)
             for summary in summaries for scene in summary.get("episodes", ()) for instruction in scene["instructions"]]
    looks: dict[str, list[str]] = {}
    for _, pair, _ in rows:
        for name in pair:
            entry = _entry(table, name)
            if entry["description"] not in looks.setdefault(entry["kind"], []):
                looks[entry["kind"]].append(entry["description"])
    return [r[0] for r in rows], [r[2] for r in rows], looks


def fit_text_namer(namer, encoder, objects: tuple[str, ...], instructions: list[str],
                   pairs: list[tuple[str, str]], looks: dict[str, list[str]], steps: int = 400,
                   lr: float = 1e-3, l2: float = 1e-2) -> float:
    """Set the namer's kinds (each the mean embedding of its looks' descriptions; a kind
    with none: its own words) and the kinds each slot takes (those the examples put there),
    then fit its W and scale on the examples (full batch, AdamW; an L2 pull of W towards 0,
    the encoder's own similarity) -> the share of examples it names right."""
    kinds = torch.stack([encoder(looks.get(k) or [k]).mean(0) for k in objects])  # (V, E)
    index = torch.tensor([[objects.index(k) for k in pair] for pair in pairs], dtype=torch.long)  # (N, 2)
    roles = torch.zeros(2, len(objects), dtype=torch.bool)
    for slot in range(2):
        roles[slot, index[:, slot]] = True
    namer.set_kinds(kinds.to(namer.weight), roles.to(namer.weight.device))
    embedded = encoder(instructions).to(namer.weight)  # (N, E)
    index = index.to(namer.weight.device)
    params = [namer.weight, namer.log_scale]
    optimizer = torch.optim.AdamW(params, lr=lr, weight_decay=0.0)
    with torch.enable_grad():
        for p in params:
            p.requires_grad_(True)
        for _ in range(steps):
            loss = namer.loss(embedded, index) + l2 * (namer.weight ** 2).sum()
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
        for p in params:
            p.requires_grad_(False)
    with torch.no_grad():
        return float((namer.logits(embedded).argmax(-1) == index).all(-1).float().mean())


@dataclass
class LocalizerConfig(LoopConfig):
    """Fine-tune an object_poses policy's localizer on the demonstrations and its own rollouts."""

    policy: str = ""  # the object_poses policy checkpoint to refine (required)
    dataset: str = ""  # the annotated dataset its stage 2 trained on (required)
    frames: list[str] = field(default_factory=list)  # rollout-frames files (`intentionvla train collect-poses`)
    frames_share: float = 0.5  # of each batch, drawn from the rollout frames
    steps: int = 1200
    batch_size: int = 64
    lr: float = 2e-4
    weight_decay: float = 0.01
    warmup_steps: int = 100
    # "per-object": first split a joint readout (each object's height and yaw from its own
    # features; model.object_poses.localizer.ObjectLocalizer.split_readout); "": keep the policy's
    readout: str = ""
    # grow the head's objects by the ones the frames name that it lacks (the kinds of
    # `train collect-grounding`'s scenes); off: such frames are an error
    add_objects: bool = False
    # "text": name the objects from the instruction by a sentence encoder (model.object_poses.namer),
    # fitted here on the demonstrations' and the grounding scenes' instructions; "": keep
    # the policy's namer (a text namer is refitted to the head's objects)
    namer: str = ""
    text_encoder: str = ""  # the sentence encoder's folder ("": all-MiniLM-L6-v2 from its wheel)

    def run_config(self) -> dict[str, Any]:
        keep = ("policy", "frames", "frames_share", "seed", "batch_size", "grad_accum", "readout", "add_objects",
                "namer", "text_encoder")
        return {"stage": "localizer", **{k: getattr(self, k) for k in keep}}


class LocalizerObjective(nn.Module):
    """forward(batch) -> the localizer's loss told the true objects (model.object_poses.localizer)."""

    def __init__(self, head) -> None:
        super().__init__()
        self.head = head

    @staticmethod
    def loss_weight(batch: dict[str, torch.Tensor]) -> int:
        return int(batch["maps"].shape[0])

    def forward(self, batch: dict[str, torch.Tensor]) -> torch.Tensor:
        maps = batch["maps"].float()
        loss = self.head.localizer.loss(maps, batch["raw_state"], self.head.selector(batch["objects"]),
                                        batch["env_state"], batch["pixels"])
        return loss + self.head.presence_loss(maps, batch)  # the text namer's


@one_writer
def refine_localizer(cfg: LocalizerConfig) -> LoopResult:
    """Fine-tune `cfg.policy`'s localizer and write the policy to `cfg.out`."""
    from intentionvla.model import load_policy, save_policy

    if not (cfg.policy and cfg.dataset and cfg.frames):
        raise ValueError("--policy, --dataset and --frames are required")
    if not 0.0 <= cfg.frames_share <= 1.0:
        raise ValueError(f"--frames-share is a share of each batch, in [0, 1]; got {cfg.frames_share}")
    if cfg.readout not in ("", "per-object"):
        raise ValueError(f"--readout is 'per-object' (split the policy's joint readout) or '' (keep it), got {cfg.readout!r}")
    if cfg.namer not in ("", "text"):
        raise ValueError(f"--namer is 'text' (a sentence encoder names the objects) or '' (keep the policy's), "
                         f"got {cfg.namer!r}")
    run_config, done = begin_run(cfg, cfg.run_config(), (CACHE_DIR,), dataset=cfg.dataset)
    if done is not None:
        return done
    accelerator = make_accelerator(cfg.mixed_precision)
    resuming = cfg.resume and has_train_state(Path(cfg.out))
    loaded = load_policy(cfg.out if resuming else cfg.policy, device=accelerator.device)
    policy, pcfg = loaded.policy, loaded.policy.config
    head = policy.object_poses
    if head is None:
        raise ValueError(f"{cfg.policy} was built without a pose head: it has no localizer to refine")
    if cfg.readout and pcfg.pose.readout != cfg.readout:  # a resumed run was split already
        head.localizer.split_readout()
        pcfg.pose.readout = cfg.readout
    demos = Stage2Dataset.from_dataset(cfg.dataset, pcfg.policy_type, pcfg.chunk_size, loaded.normalizer,
                                       pcfg.camera, pcfg.use_state, pcfg.action_space)
    # the rollout frames carry the simulator's true poses: the demonstrations' labels must be
    # the same kind, the ones the policy's stage 2 learned from
    source = (loaded.extra.get("train") or {}).get("pose_labels", "environment_state")
    if source != "environment_state":
        raise ValueError(f"{cfg.policy}'s pose head learned the annotation's object poses (train stage2 "
                         f"--pose-labels {source}); refining it on rollout frames labelled with the simulator's "
                         f"true poses would mix two kinds of label: train stage 2 with --pose-labels "
                         f"environment_state to refine it")
    labels, calibration = object_pose_labels(demos, head, source)
    labels.pop("pose_condition")
    frames = [read_training_frames(f, calibration) for f in cfg.frames]  # checked before the caching
    summaries = [summary for _, summary in frames]
    if cfg.add_objects:  # appended: the demonstrations' indices stay
        head.add_objects([n for summary in summaries for n in summary["objects"]])
        pcfg.pose.objects = list(head.objects)
    rollouts = [indexed_by(t, summary, head.objects, f) for (t, summary), f in zip(frames, cfg.frames)]
    namer_report = {k: v for k, v in loaded.extra.get("localizer", {}).items() if k == "namer"} if resuming else {}
    if (cfg.namer == "text" or head.namer is not None) and not resuming:
        namer_report = fit_namer(policy, demos, summaries, cfg.text_encoder)
    if head.presence is not None:  # its labels: every frame's scene
        table = object_table(summaries)
        labels.update(demo_scene_labels(demos, head.objects, table))
        for rollout, summary in zip(rollouts, summaries):
            rollout.update(scene_labels(frame_scenes(summary, len(rollout["maps"])), head.objects, table))
    fingerprint = {"policy": checkpoint_fingerprint(cfg.policy), "dataset": dataset_fingerprint(cfg.dataset)}
    labels["maps"] = build_or_load_pose_maps(Path(cfg.out) / CACHE_DIR, fingerprint, head, demos,
                                             progress=cfg.progress)
    parts = [labels, *rollouts]
    data = {k: torch.cat([p[k] for p in parts]) for k in labels}  # demonstrations first
    n_demo, n_frames = len(demos), int(data["maps"].shape[0]) - len(demos)
    weights = np.concatenate([np.full(n_demo, (1 - cfg.frames_share) / n_demo),
                              np.full(n_frames, cfg.frames_share / max(n_frames, 1))])

    policy.requires_grad_(False)
    head.localizer.requires_grad_(True)
    if head.presence is not None:
        head.presence.requires_grad_(True)
    named = [(n, p) for n, p in policy.named_parameters() if p.requires_grad]
    device = accelerator.device

    def make_batch(indices: np.ndarray) -> dict[str, torch.Tensor]:
        idx = torch.from_numpy(indices)
        return {k: v[idx].to(device) for k, v in data.items()}

    extra = {**loaded.extra, "stage": "localizer", "init": str(cfg.policy),
             "localizer": {"train": resolved(cfg), "demo_frames": n_demo, "rollout_frames": n_frames,
                           **namer_report},
             "command": command_line("intentionvla train localizer", cfg)}
    extra.pop("train", None)  # the stage-2 config it came from: `train resume` must not rerun stage 2 here

    def save_checkpoint(path: Path, write_extra) -> None:
        save_policy(policy, path, loaded.normalizer, extra, write_extra)

    head.localizer.train()
    return run_training(config=cfg, objective=LocalizerObjective(head), named_params=named,
                        order=SampleOrder(len(weights), cfg.seed, weights), make_batch=make_batch,
                        save_checkpoint=save_checkpoint, run_config=run_config, accelerator=accelerator,
                        carry=(CACHE_DIR,))


def fit_namer(policy, demos: Stage2Dataset, summaries: list[dict[str, Any]], text_encoder: str = "") -> dict[str, Any]:
    """Give the policy a text namer over its head's objects (and a new presence head), the
    namer fitted on `demos`' and the frames files' instructions (`summaries`, their catalog
    naming every object's kind) -> what the checkpoint records. `text_encoder`: the sentence
    encoder's folder ("": the policy's, else all-MiniLM-L6-v2 from its wheel)."""
    from intentionvla.model.object_poses.text_encoder import sentence_encoder

    pcfg, head = policy.config, policy.object_poses
    encoder_path = text_encoder or (pcfg.pose.text_encoder if pcfg.pose.namer == "text" else "")
    encoder = sentence_encoder(encoder_path)
    pcfg.pose.namer, pcfg.pose.text_encoder = "text", encoder_path
    head.set_text_namer(encoder.dim)
    instructions, pairs, looks = namer_examples(demos, summaries)
    accuracy = fit_text_namer(head.namer, encoder, head.objects, instructions, pairs, looks)
    return {"namer": {"examples": len(instructions), "train_accuracy": accuracy, "looks": looks}}


def fit_presence(head, maps: torch.Tensor, scenes: dict[str, torch.Tensor], steps: int = 200,
                 batch_size: int = 16, lr: float = 1e-3, seed: int = 0) -> float:
    """Fit the head's presence head (model.object_poses.namer.KindPresence) on frozen pose maps (n, T, C)
    and their scene_labels, alone (AdamW, random batches; the maps do not change as the
    policy trains, so it need not train beside it) -> the share of frames whose every kind
    it then tells right (in or not in the scene)."""
    presence, known = head.presence, scenes["scene_known"]
    rows = known.nonzero().squeeze(1)
    if not len(rows):
        raise ValueError("no frame's scene is known: the presence head has nothing to learn from")
    device = next(presence.parameters()).device
    generator = torch.Generator().manual_seed(seed)
    optimizer = torch.optim.AdamW(presence.parameters(), lr=lr)
    with torch.enable_grad():
        presence.requires_grad_(True)
        for _ in range(steps):
            pick = rows[torch.randint(len(rows), (batch_size,), generator=generator)]
            loss = head.presence_loss(maps[pick].to(device).float(), {k: v[pick].to(device) for k, v in scenes.items()})
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
        presence.requires_grad_(False)
    with torch.no_grad():
        right = [((presence(maps[chunk].to(device).float()) > 0) == scenes["scene"][chunk].to(device).bool()).all(-1)
                 for chunk in rows.split(256)]
    return float(torch.cat(right).float().mean())


def _same_camera(a: dict, b: dict) -> bool:
    """Two calibrations of one camera pose and field of view (at any image size)."""
    def unit_k(c: dict) -> np.ndarray:
        return np.asarray(c["K"], dtype=np.float64)[:2] / np.array([[c["width"]], [c["height"]]], dtype=np.float64)

    return all(np.allclose(np.asarray(a[k]), np.asarray(b[k]), atol=1e-5) for k in ("R", "t")) and np.allclose(
        unit_k(a), unit_k(b), atol=1e-5)

