"""Policy checkpoints: one directory, written atomically, loaded without unpickling.

    CKPT/
      config.json          {"format_version", "policy_type", "policy": PolicyConfig, "extra": {...}, "versions"};
                           extra["execution"] = {"steps_per_chunk": N}: the actions to execute from each
                           chunk before the next call, as the recipe measured them (stage 2 writes it)
      model.safetensors    learnable queries + action expert (connector, DiT, state token), fp32
      backbone/            the backbone's save_pretrained: Qwen2.5-VL config.json + model.safetensors
                           (sharded with model.safetensors.index.json when large); the composite
                           config.json + lm/ + vision.safetensors (model.composite)
      tokenizer.json, tokenizer_config.json, processor_config.json
      normalization.json   action / state statistics (see normalization.Normalizer)
      train_state/         optional, written by the trainer through `write_extra`
      intentionvla_checkpoint.json   the marker: {"marker", "kind" (stage1, stage2, localizer,
                           policy, ...), "files": every file the checkpoint was written with};
                           written last, before the swap (`checkpoint_dir`)

Only what a marker lists (or what the replacement holds too) is ever deleted: replacing
a folder that holds anything else (a user's eval_results.json, videos/, a Hugging Face
model's notes) raises ValueError and leaves the folder as it was.

    save_policy(policy, out_dir, normalizer, extra_config=None, write_extra=None)
    load_policy(path, device="cpu", dtype=None, expected_policy_type=None) -> LoadedPolicy
    save_tiny_checkpoint(out_dir, policy_type, texts=(), normalizer=None, seed=0, **overrides)
"""
from __future__ import annotations

import json
import os
import shutil
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
import transformers
from safetensors import SafetensorError
from safetensors.torch import load_file, save_file

from intentionvla.core.atomic import read_json
from intentionvla.core.schema import ACTION_DIM, STATE_DIM

from .backbone import TORCH_DTYPES, load_hf_backbone
from .configuration_intentionvla import POLICY_TYPES, PolicyConfig
from .modeling_intentionvla import IntentionVLAPolicy
from .normalization import FeatureStats, Normalizer
from .presets import build_processor, build_tiny_policy, load_tokenizer

FORMAT_VERSION = 1
CONFIG_FILE = "config.json"
WEIGHTS_FILE = "model.safetensors"
BACKBONE_DIR = "backbone"
NORMALIZATION_FILE = "normalization.json"
MARKER_FILE = "intentionvla_checkpoint.json"
MARKER = "intentionvla checkpoint"


@dataclass
class LoadedPolicy:
    policy: IntentionVLAPolicy  # in eval mode; policy.processor / policy.tokenizer attached
    normalizer: Normalizer
    extra: dict[str, Any] = field(default_factory=dict)  # the trainer's extra_config
    path: Path | None = None


def action_expert_state(policy: IntentionVLAPolicy) -> dict[str, torch.Tensor]:
    """Everything outside the backbone: queries + action expert, as fp32 contiguous tensors."""
    return {k: v.detach().float().contiguous().cpu()
            for k, v in policy.state_dict().items() if not k.startswith("backbone.")}


def save_policy(
    policy: IntentionVLAPolicy,
    out_dir: str | Path,
    normalizer: Normalizer,
    extra_config: dict[str, Any] | None = None,
    write_extra: Callable[[Path], None] | None = None,
    max_shard_size: str = "2GB",
) -> Path:
    """Write the checkpoint to a temporary sibling directory, then swap it into place.

    `write_extra(tmp_dir)` may add files (e.g. train_state/) before the swap, so they land
    atomically with the weights. A LoRA-wrapped backbone must be merged first."""
    if any("lora_" in name for name, _ in policy.backbone.named_parameters()):
        raise ValueError("the backbone has unmerged LoRA adapters: merge them "
                         "(peft merge_and_unload) before save_policy")
    extra_config = dict(extra_config or {})
    json.dumps(extra_config)  # fail early on non-JSON extra config
    out = Path(out_dir)
    with checkpoint_dir(out, checkpoint_kind(extra_config.get("stage"))) as tmp:
        config = {
            "format_version": FORMAT_VERSION,
            "policy_type": policy.config.policy_type,
            "policy": policy.config.to_dict(),
            "extra": extra_config,
            "versions": {"torch": torch.__version__, "transformers": transformers.__version__},
        }
        (tmp / CONFIG_FILE).write_text(json.dumps(config, indent=2))
        save_file(action_expert_state(policy), str(tmp / WEIGHTS_FILE), metadata={"format": "pt"})
        policy.backbone.save_pretrained(str(tmp / BACKBONE_DIR), max_shard_size=max_shard_size)
        policy.processor.save_pretrained(str(tmp))
        normalizer.save(tmp / NORMALIZATION_FILE)
        if write_extra is not None:
            write_extra(tmp)
    return out


def checkpoint_kind(stage: Any) -> str:
    """The marker's kind of a checkpoint trained by `stage` (1, 2, "localizer"; None: "policy")."""
    if stage is None or stage == "":
        return "policy"
    return f"stage{stage}" if isinstance(stage, int) else str(stage)


def files_under(folder: Path) -> list[str]:
    """Every file (or link) under `folder`, as sorted relative POSIX paths."""
    return sorted(p.relative_to(folder).as_posix() for p in folder.rglob("*") if not p.is_dir() or p.is_symlink())


def read_marker(folder: str | os.PathLike) -> dict[str, Any] | None:
    """`folder`'s checkpoint marker ({"kind", "files", ...}), or None when it has no valid one."""
    path = Path(folder) / MARKER_FILE
    try:
        marker = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    if not (isinstance(marker, dict) and marker.get("marker") == MARKER and isinstance(marker.get("kind"), str)
            and isinstance(marker.get("files"), list)):
        return None
    return marker


def _write_marker(tmp: Path, kind: str) -> None:
    files = [f for f in files_under(tmp) if f != MARKER_FILE] + [MARKER_FILE]
    (tmp / MARKER_FILE).write_text(json.dumps({"marker": MARKER, "format_version": FORMAT_VERSION,
                                               "kind": kind, "files": files}, indent=1))


@contextmanager
def checkpoint_dir(out: Path, kind: str = "policy") -> Iterator[Path]:
    """A temporary sibling folder of `out` to write a checkpoint into: marked as a checkpoint
    of `kind` and swapped into place (`swap_into_place`) when the block ends, removed if it raises."""
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.parent / f".{out.name}.tmp-{os.getpid()}"
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir()
    try:
        yield tmp
        _write_marker(tmp, kind)
        swap_into_place(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def check_replaceable(out: Path, tmp: Path) -> None:
    """Raise ValueError unless replacing `out` by `tmp` deletes only files this project
    wrote: those its marker lists, or that `tmp` holds too (the run's own files carried over;
    an unmarked folder of an older version holds only such files). A marked checkpoint is
    replaced only by one of the same kind."""
    if not out.is_dir():
        raise ValueError(f"cannot write a checkpoint to {out}: it exists and is not a folder")
    marker, new = read_marker(out), read_marker(tmp)
    if marker is not None and new is not None and marker["kind"] != new["kind"]:
        raise ValueError(f"refusing to replace {out}: it holds a {marker['kind']} checkpoint, this is a "
                         f"{new['kind']} one")
    listed = set(marker["files"]) if marker is not None else set()
    foreign = [f for f in files_under(out) if f not in listed and not (tmp / f).exists()]
    if foreign:
        what = "a checkpoint" if marker is not None else "not a checkpoint this project marked"
        raise ValueError(f"refusing to replace {out}: it is {what} and holds files this project did not write: "
                         f"{foreign[:5]}{' ...' if len(foreign) > 5 else ''} (move them out, or choose another folder)")


def swap_into_place(tmp: Path, out: Path) -> None:
    """Atomic rename of tmp onto out; a previous checkpoint is moved aside, then deleted,
    only when `check_replaceable` allows it (else ValueError, `out` untouched)."""
    old = out.parent / f".{out.name}.old-{os.getpid()}"
    if out.exists() or out.is_symlink():
        check_replaceable(out, tmp)
        os.replace(out, old)
    os.replace(tmp, out)
    shutil.rmtree(old, ignore_errors=True)


def read_config(path: str | Path) -> tuple[PolicyConfig, dict[str, Any]]:
    """Parse and validate CKPT/config.json -> (PolicyConfig, extra)."""
    file = Path(path) / CONFIG_FILE
    if not file.is_file():
        raise FileNotFoundError(f"not a policy checkpoint: {file} is missing")
    data = read_json(file, "policy config", version=("format_version", FORMAT_VERSION))
    if "policy" not in data:
        raise ValueError(f"{file} has no 'policy' section")
    if data["policy"].get("policy_type") not in POLICY_TYPES:
        raise ValueError(f"{file}: policy_type must be one of {list(POLICY_TYPES)}, "
                         f"got {data['policy'].get('policy_type')!r}")
    return PolicyConfig.from_dict(data["policy"]), data.get("extra", {})


def load_policy(
    path: str | Path,
    device: str | torch.device = "cpu",
    dtype: str | torch.dtype | None = None,
    expected_policy_type: str | None = None,
) -> LoadedPolicy:
    """Load a checkpoint written by save_policy (safetensors + JSON only; no pickle).

    dtype overrides the backbone dtype stored in the config ("bfloat16", torch.bfloat16...);
    the queries and action expert always run in fp32."""
    path = Path(path)
    if not path.is_dir():
        raise FileNotFoundError(f"checkpoint directory not found: {path}")
    missing = [name for name in (CONFIG_FILE, WEIGHTS_FILE, NORMALIZATION_FILE, f"{BACKBONE_DIR}/config.json")
               if not (path / name).is_file()]
    if missing:
        raise FileNotFoundError(f"checkpoint {path} is incomplete, missing: {missing}")
    config, extra = read_config(path)
    if expected_policy_type is not None and config.policy_type != expected_policy_type:
        raise ValueError(f"checkpoint {path} holds a {config.policy_type!r} policy, "
                         f"expected {expected_policy_type!r}")
    if dtype is not None:
        config.backbone.dtype = _dtype_name(dtype)

    try:
        load = load_hf_backbone
        if config.backbone.family == "composite":
            from .composite import load_composite_backbone as load
        backbone = load(str(path / BACKBONE_DIR), config.backbone.dtype, device=device)
    except (RuntimeError, OSError, SafetensorError) as exc:  # size mismatch, missing/corrupt/truncated files
        raise ValueError(f"cannot load backbone weights from {path / BACKBONE_DIR}: {exc}") from exc
    processor = build_processor(config.backbone, load_tokenizer(path))
    policy = IntentionVLAPolicy(config, backbone, processor)
    _load_action_expert(policy, path / WEIGHTS_FILE)
    policy = policy.to(device).eval()
    return LoadedPolicy(policy, Normalizer.load(path / NORMALIZATION_FILE), extra, path)


def _load_action_expert(policy: IntentionVLAPolicy, file: Path) -> None:
    try:
        state = load_file(str(file))
    except (SafetensorError, OSError) as exc:
        raise ValueError(f"{file} is not a readable safetensors file: {exc}") from exc
    expected = {k: v for k, v in policy.state_dict().items() if not k.startswith("backbone.")}
    missing = sorted(set(expected) - set(state))
    unexpected = sorted(set(state) - set(expected))
    mismatched = [f"{k}: checkpoint {tuple(state[k].shape)} vs config {tuple(v.shape)}"
                  for k, v in expected.items() if k in state and state[k].shape != v.shape]
    if missing or unexpected or mismatched:
        raise ValueError(f"{file} does not match the policy config: missing={missing[:5]} "
                         f"unexpected={unexpected[:5]} shape_mismatch={mismatched[:5]}")
    policy.load_state_dict(state, strict=False)


def _dtype_name(dtype: str | torch.dtype) -> str:
    if isinstance(dtype, torch.dtype):
        names = {v: k for k, v in TORCH_DTYPES.items()}
        if dtype not in names:
            raise ValueError(f"unsupported dtype {dtype}; use one of {list(TORCH_DTYPES)}")
        return names[dtype]
    if dtype not in TORCH_DTYPES:
        raise ValueError(f"unsupported dtype {dtype!r}; use one of {list(TORCH_DTYPES)}")
    return dtype


def default_action_stats(action_dim: int = ACTION_DIM, state_dim: int = STATE_DIM) -> Normalizer:
    """Plausible stats for a random-weight policy (deltas of +-2 cm / 0.1 rad, gripper 0..1)."""
    def feature(low: list[float], high: list[float]) -> FeatureStats:
        lo, hi = np.array(low), np.array(high)
        return FeatureStats(lo, hi, (lo + hi) / 2, (hi - lo) / 4)

    action = feature([-0.02] * 3 + [-0.1] * 3 + [0.0], [0.02] * 3 + [0.1] * 3 + [1.0])
    state = feature([-0.5, -0.5, 0.0, -np.pi, -np.pi, -np.pi, 0.0], [0.5, 0.5, 0.5, np.pi, np.pi, np.pi, 1.0])
    if action_dim != ACTION_DIM or state_dim != STATE_DIM:
        action = feature([-1.0] * action_dim, [1.0] * action_dim)
        state = feature([-1.0] * state_dim, [1.0] * state_dim)
    return Normalizer({"action": action, "state": state})


def save_tiny_checkpoint(out_dir: str | Path, policy_type: str = "intentionvla", texts: Iterable[str] = (),
                         normalizer: Normalizer | None = None, seed: int = 0, **overrides: Any) -> Path:
    """A random-weight tiny checkpoint in about a second (for serving / eval tests and demos)."""
    policy = build_tiny_policy(policy_type, texts, seed=seed, **overrides)
    cfg = policy.config
    normalizer = normalizer or default_action_stats(cfg.action_dim, cfg.state_dim)
    return save_policy(policy, out_dir, normalizer, {"note": "random weights (untrained)", "seed": seed})
