"""Which objects does a trained object_poses policy name, per suite? (rung 2's first check)

A policy built with `object_poses` names the object that moves and where it goes from the
VLM's prompt state (PolicyConfig.pose_selector) before it locates them; when the naming is
wrong, nothing after it can succeed. This scores that choice on the first frame of each
trial eval would run (same plan, same seeds), without rolling out:

    python benchmarks/object_naming.py --policy CKPT [--suites id-direct,unseen-instruction]
        [--trials 10] [--seed 0] [--json OUT]

Per suite: the share of trials whose (object, destination) pair is the task's, and the
pairs named per instruction where it is not. A task whose objects are not among the
policy's `pose_objects` (novel objects, the HRI hands) cannot be named right and counts as
wrong (the report says how many).
"""
from __future__ import annotations

import argparse
import json
import os
from collections import Counter, defaultdict

import torch

from intentionvla.core.grammar import humanize


def name_first_frames(policy_path: str, suites: list[str], trials: int, seed: int) -> dict:
    from intentionvla.eval.runner import make_env, parse_suites, plan_trials
    from intentionvla.infer.policy import CheckpointPolicy

    policy = CheckpointPolicy.from_checkpoint(policy_path)
    model = policy.engine.policy
    head = model.object_poses
    if head is None:
        raise SystemExit(f"{policy_path} was built without object_poses: it names no objects")
    plan = plan_trials(parse_suites(suites), trials, seed)
    env = make_env({"cameras": (policy.camera,)})
    results: dict[str, dict] = defaultdict(lambda: {"right": 0, "trials": 0, "unnameable": 0,
                                                    "wrong": defaultdict(Counter)})
    try:
        for spec in plan:
            obs, info = env.reset(seed=spec.seed, options={"task": spec.task, "instruction": spec.instruction,
                                                            "instruction_kind": spec.instruction_kind})
            truth = (humanize(info["target_object"]), humanize(info["placement_object"]))
            vlm = policy.engine.query_states(obs["images"][policy.camera], spec.instruction)
            with torch.no_grad():
                logits = head.object_logits(model.selector_states(vlm.features, vlm.prompt_state))  # (1, 2, V)
            named = tuple(head.objects[i] for i in logits[0].argmax(-1).tolist())
            row = results[spec.suite]
            row["trials"] += 1
            row["unnameable"] += not set(truth) <= set(head.objects)
            if named == truth:
                row["right"] += 1
            else:
                row["wrong"][f"{spec.task}: {spec.instruction}"][" -> ".join(named)] += 1
    finally:
        env.close()
    return {suite: {"accuracy": row["right"] / row["trials"], "right": row["right"], "trials": row["trials"],
                    "unnameable": row["unnameable"],
                    "wrong": {k: dict(v) for k, v in sorted(row["wrong"].items())}}
            for suite, row in results.items()}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--policy", required=True, help="checkpoint built with object_poses")
    parser.add_argument("--suites", default="id-direct,id-intention,unseen-instruction")
    parser.add_argument("--trials", type=int, default=10, help="first frames per task and suite (eval's plan)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", default=None)
    args = parser.parse_args(argv)
    os.environ.setdefault("MUJOCO_GL", "egl")
    torch.set_num_threads(1)
    report = name_first_frames(args.policy, args.suites.split(","), args.trials, args.seed)
    for suite, row in report.items():
        print(f"{suite}: named right on {row['right']}/{row['trials']} first frames ({row['accuracy']:.0%}); "
              f"{row['unnameable']} trials ask for objects the policy does not know")
        for where, named in row["wrong"].items():
            print(f"    {where}  named {named}")
    if args.json:
        from intentionvla.core.atomic import write_json

        write_json(args.json, {"policy": args.policy, "seed": args.seed, "trials": args.trials, "suites": report})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
