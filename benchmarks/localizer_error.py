"""An object_poses policy's localizer on rollout frames: how far its estimates are from the
simulator's true poses, per (object, destination) pair, with the gripper open and closed.

    python benchmarks/localizer_error.py --policy CKPT --frames F [F ...] [--json OUT]
        [--hold-placement REF]
    python benchmarks/localizer_error.py --policy CKPT --collect-hri OUT [--trials 10 --seed 1]

`--frames`: rollout-frames files (`intentionvla train collect-poses`); the localizer is told
each frame's true objects, as in training. Kept frames from seeds and suites the refinement
did not train on are a held-out check of a refinement before any evaluation.
`--hold-placement REF`: also with the destination's pooled features (coarse and fine) held
at their mean over REF's frames of the same (object, destination) pair, which a per-object
readout ignores and a joint one does not: how much the destination's look moves the
target's estimate (docs/results.md, section 29).
`--collect-hri OUT`: roll the policy out on hri-static and hri-moving and keep their frames,
the person's hand labelled as the head's "hand" (object_naming.STAND_INS); such a file is
refused as training data.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch

from object_naming import STAND_INS

OPEN = 0.9  # gripper state above this: open (the demonstrations' closed grasps read 0.0-0.86)
HRI_SUITES = ("hri-static", "hri-moving")


def _estimates(head, tensors: dict, pair: tuple[int, int] | None = None, hold: torch.Tensor | None = None):
    """-> (estimated raw poses (n, 10), the joint readout's inputs (n, I) or None) over the
    frames (of `pair` only, if given), the destination's features replaced by `hold`."""
    localizer = head.localizer.eval()
    keep = torch.ones(len(tensors["objects"]), dtype=torch.bool) if pair is None else \
        (tensors["objects"] == torch.tensor(pair)).all(1)
    seen = []

    def swap(_module, args):
        x = args[0]
        seen.append(x.detach())
        if hold is None:
            return None
        x = x.clone()
        x[:, localizer.joint_columns(1)["pooled"]] = hold
        return (x,)

    handle = localizer.mlp.register_forward_pre_hook(swap) if localizer.readout == "joint" else None
    maps, state, objects = (tensors[k][keep] for k in ("maps", "raw_state", "objects"))
    try:
        with torch.no_grad():
            out = [localizer.predict(maps[i:i + 256].float(), state[i:i + 256], head.selector(objects[i:i + 256].long()))
                   for i in range(0, len(maps), 256)]
    finally:
        if handle is not None:
            handle.remove()
    return keep, torch.cat(out), (torch.cat(seen) if seen else None)


def _mm(errors: np.ndarray) -> list[float]:
    return [round(float(v), 1) for v in np.median(errors, 0)]


def _summary(head, tensors: dict, keep: torch.Tensor, estimate: torch.Tensor) -> dict:
    """Median absolute errors (mm) per (object, destination), gripper open / closed."""
    true, state = tensors["env_state"][keep].numpy(), tensors["raw_state"][keep].numpy()
    objects = tensors["objects"][keep].numpy()
    error = 1000 * np.abs(estimate.numpy() - true)
    rows = {}
    for target, placement in sorted({tuple(p) for p in objects.tolist()}):
        for grip, mask in (("open", state[:, 6] > OPEN), ("closed", state[:, 6] <= OPEN)):
            mask = mask & (objects[:, 0] == target) & (objects[:, 1] == placement)
            if mask.any():
                rows[f"{head.objects[target]} -> {head.objects[placement]}, gripper {grip}"] = {
                    "frames": int(mask.sum()), "target_xyz_mm": _mm(error[mask, 0:3]),
                    "placement_xyz_mm": _mm(error[mask, 5:8])}
    return rows


def score(policy: str, frames: list[str], hold_placement: str | None = None) -> dict:
    from intentionvla.data.pose_frames import read_pose_frames
    from intentionvla.infer.policy import CheckpointPolicy

    head = CheckpointPolicy.from_checkpoint(policy).engine.policy.object_poses
    if head is None:
        raise SystemExit(f"{policy} was built without a pose head: it has no localizer")
    if hold_placement and head.localizer.readout != "joint":
        raise SystemExit("--hold-placement needs a joint readout: a per-object one does not read the destination")
    reference = read_pose_frames(hold_placement)[0] if hold_placement else None
    report = {"policy": policy, "readout": head.localizer.readout, "files": {}}
    for path in frames:
        tensors, summary, _ = read_pose_frames(path)
        keep, estimate, _ = _estimates(head, tensors)
        entry = {"collected": {k: summary.get(k) for k in ("policy", "suites", "trials", "seed", "rollouts",
                                                           "successes", "frames", "stand_ins")},
                 "own": _summary(head, tensors, keep, estimate)}
        if reference is not None:
            held = {}
            for pair in sorted({tuple(p) for p in tensors["objects"].tolist()}):
                ref_inputs = _estimates(head, reference, pair)[2]
                if ref_inputs is None or not len(ref_inputs):
                    continue  # the reference has no frames of this pair
                mean = ref_inputs[:, head.localizer.joint_columns(1)["pooled"]].mean(0)
                keep, estimate, _ = _estimates(head, tensors, pair, mean)
                held.update(_summary(head, tensors, keep, estimate))
            entry["placement_features_held"] = held
        report["files"][path] = entry
    return report


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--policy", required=True)
    parser.add_argument("--frames", nargs="*", default=[])
    parser.add_argument("--hold-placement", default=None)
    parser.add_argument("--collect-hri", default=None, help="write the HRI suites' frames here and stop")
    parser.add_argument("--trials", type=int, default=10)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--json", default=None)
    args = parser.parse_args()
    if args.collect_hri:
        from intentionvla.eval.pose_frames import collect_pose_frames

        print(collect_pose_frames(args.policy, list(HRI_SUITES), args.trials, args.seed, 2, args.collect_hri,
                                  stand_ins=STAND_INS))
        return
    if not args.frames:
        parser.error("--frames (or --collect-hri) is required")
    report = score(args.policy, args.frames, args.hold_placement)
    for path, entry in report["files"].items():
        print(f"{path} ({report['readout']} readout)")
        for part in ("own", "placement_features_held"):
            for name, row in entry.get(part, {}).items():
                print(f"  {'held ' if part != 'own' else ''}{name:40s} n={row['frames']:4d}  target x y z "
                      f"{row['target_xyz_mm']} mm  placement {row['placement_xyz_mm']} mm")
    if args.json:
        Path(args.json).write_text(json.dumps(report, indent=1))


if __name__ == "__main__":
    main()
