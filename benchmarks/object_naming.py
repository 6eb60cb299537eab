"""Which objects does a trained object_poses policy name, and how well does it locate them?

A policy built with a pose head (PolicyConfig.pose) names the object that moves and where it goes from the
VLM's prompt state (the mean of its text tokens') before it locates them; when the naming is
wrong, nothing after it can succeed. This scores that choice on the first frame of each
trial eval would run (same plan, same seeds), without rolling out:

    python benchmarks/object_naming.py --policy CKPT [--suites id-direct,unseen-instruction]
        [--trials 10] [--seed 0] [--along-expert 3] [--along-policy] [--json OUT]

Per suite: the share of trials whose (object, destination) pair is the task's, and the
pairs named per instruction where it is not. Per task: the localizer's error told the true
objects (median over the first frames: position in cm, the 180-degree-symmetric yaw in
degrees, for the object that moves and its destination), the policy's other input. A task
whose objects are not among the policy's `pose.objects` (novel objects, the HRI hands)
cannot be named right and counts as wrong (the report says how many); where an unknown
object has a known stand-in (STAND_INS: the HRI hands are hands), the localizer is scored
told the stand-in, which is what the policy can at best name. A policy with the text namer
(PolicyConfig.pose.namer "text", docs/training.md) names kinds: it is scored against the
task's objects' kinds (sim.objects.kind_name: the grey plate is a plate, a person's hand a hand).
`--along-expert N`: the localizer's error along N scripted-expert episodes per
in-distribution task (every 4th step, unseen seeds), before and after the grasp (a held
object is partly hidden).
`--along-policy`: the eval trials rolled out by the policy itself (closed loop, as eval
runs them): at every policy call the poses its head fed the action expert against the true
ones, and whether the target was held at each control step; each failed trial is put at
the first stage it fails (FAILURE_STAGES), with the gripper's height when it first closed
on the target (the scripted expert closes at 16.5 mm on the phone: docs/results.md section 23).
A head trained on the annotation's poses (`--pose-labels annotation`, the demo's) learns
where the gripper grasped and released in hindsight, a fixed offset from the simulator's
body poses (about 1.7 cm for the target, +5.3 cm in height above a hand): its errors here
include that offset, and its "not found" stages mean no more than the offset says.
`--oracle-poses` (with --along-policy): the head's estimate is replaced by the simulator's
true poses of the task's two objects at every call, so the action expert acts on perfect
object names and poses: the ladder's oracle for tasks rung 0 cannot run (rung 0 reads a
task one-hot, which a novel task has none of). A failure there is the action expert's.
"""
from __future__ import annotations

import argparse
import os
from collections import Counter, defaultdict

import numpy as np
import torch

from intentionvla.core.grammar import humanize


# an object the policy cannot name -> the known one it would have to be found as
STAND_INS = {"real hand": "hand", "moving hand": "hand"}


def reasoning_names(policy_path: str, engine) -> bool:
    """Whether the policy's objects are the pair its decoded reasoning names: pose namer
    "reasoning", or a stage-1 checkpoint (its pose head untrained) of the paired grammar."""
    from intentionvla.core.atomic import read_json

    stage = (read_json(os.path.join(policy_path, "config.json"), "checkpoint config").get("extra") or {}).get("stage")
    return bool(engine.reasoning_objects) and (stage == 1 or engine.config.pose is not None and engine.config.pose.namer == "reasoning")


def name_first_frames(policy_path: str, suites: list[str], trials: int, seed: int, blank_image: bool = False) -> dict:
    from intentionvla.core.grammar import named_pair
    from intentionvla.eval.runner import make_env, parse_suites, plan_trials
    from intentionvla.infer.policy import CheckpointPolicy
    from intentionvla.model.object_poses.text_encoder import sentence_encoder
    from intentionvla.sim.objects import kind_name

    policy = CheckpointPolicy.from_checkpoint(policy_path)
    model = policy.engine.policy
    head = model.object_poses
    by_reasoning = reasoning_names(policy_path, policy.engine)
    if head is None and not by_reasoning:
        raise SystemExit(f"{policy_path} names no objects: it has no pose head and its reasoning no pair")
    plan = plan_trials(parse_suites(suites), trials, seed)
    encoder = sentence_encoder(model.config.pose.text_encoder) if head is not None and head.namer is not None else None
    known = set(head.objects) if head is not None else set(policy.engine.reasoning_objects)
    env = make_env({"cameras": (policy.camera,)})
    results: dict[str, dict] = defaultdict(lambda: {"right": 0, "trials": 0, "unnameable": 0,
                                                    "wrong": defaultdict(Counter)})
    errors: dict[str, list[np.ndarray]] = defaultdict(list)  # task -> [(4,) target cm, deg, placement cm, deg]
    try:
        for spec in plan:
            obs, info = env.reset(seed=spec.seed, options={"task": spec.task, "instruction": spec.instruction,
                                                            "instruction_kind": spec.instruction_kind})
            truth = (humanize(info["target_object"]), humanize(info["placement_object"]))
            image = obs["images"][policy.camera]
            if blank_image:  # what the words alone name: a uniform grey image
                image = np.full_like(image, 128)
            if by_reasoning:  # the pair the decoded reasoning leads with ("phone to hand: ...")
                named = named_pair(policy.engine.query_states(image, spec.instruction).reasoning) or ("?", "?")
            elif head.namer is not None:  # the text namer names kinds ("real hand" is a hand)
                truth = tuple(kind_name(n) for n in truth)
                index = head.name_objects(head.maps(image[None]), [spec.instruction], encoder)[0]
            else:
                vlm = policy.engine.query_states(image, spec.instruction)
                with torch.no_grad():  # (1, 2, V) -> (2,)
                    index = head.object_logits(model.selector_states(vlm.prompt_state))[0].argmax(-1)
            if not by_reasoning:
                named = tuple(head.objects[i] for i in index.tolist())
            row = results[spec.suite]
            row["trials"] += 1
            row["unnameable"] += not set(truth) <= known
            located = tuple(n if n in known else STAND_INS.get(n, n) for n in truth)
            if head is not None and set(located) <= set(head.objects):
                errors[spec.task].append(localization_error(head, obs["images"][policy.camera], obs["state"],
                                                            info, located))
            if named == truth:
                row["right"] += 1
            else:
                row["wrong"][f"{spec.task}: {spec.instruction}"][" -> ".join(named)] += 1
    finally:
        env.close()
    naming = {suite: {"accuracy": row["right"] / row["trials"], "right": row["right"], "trials": row["trials"],
                      "unnameable": row["unnameable"],
                      "wrong": {k: dict(v) for k, v in sorted(row["wrong"].items())}}
              for suite, row in results.items()}
    keys = ("target_cm", "target_yaw_deg", "placement_cm", "placement_yaw_deg")
    located = {task: {**dict(zip(keys, np.round(np.median(np.stack(rows), axis=0), 2).tolist())), "frames": len(rows)}
               for task, rows in sorted(errors.items())}
    return {"naming": naming, "localization": located}


def localization_error(head, image: np.ndarray, state: np.ndarray, info: dict, truth: tuple[str, str]) -> np.ndarray:
    """The localizer told the true objects, on one frame (H, W, 3) at end-effector state (7,)
    -> (4,): target position error (cm), target yaw error (deg, modulo 180), the same for the
    placement."""
    state = torch.from_numpy(np.asarray(state, dtype=np.float32))[None]
    with torch.no_grad():
        maps = head.maps(image[None])
        pose = head.localizer.predict(maps, state, head.selector(head.object_index([truth])))[0].numpy()  # (10,)
    true = np.asarray(info["environment_state"], dtype=np.float64)  # (10,) as ENV_STATE_NAMES
    out = []
    for offset in (0, 5):  # target, placement: x, y, z, cos 2yaw, sin 2yaw
        position = 100 * np.linalg.norm(pose[offset:offset + 3] - true[offset:offset + 3])
        two_yaw = np.arctan2(pose[offset + 4], pose[offset + 3]) - np.arctan2(true[offset + 4], true[offset + 3])
        out += [position, np.degrees(abs((two_yaw + np.pi) % (2 * np.pi) - np.pi)) / 2]
    return np.asarray(out)


def along_expert(policy_path: str, episodes: int, seed: int = 50_000) -> dict:
    """Median localizer error (told the true objects) along scripted-expert episodes of each
    in-distribution task, split by phase: {task: {"before_grasp": {...}, "grasped": {...}}}."""
    from intentionvla.eval.runner import make_env
    from intentionvla.infer.policy import CheckpointPolicy
    from intentionvla.sim.expert import ScriptedExpert
    from intentionvla.sim.tasks import get_task, suite_tasks

    policy = CheckpointPolicy.from_checkpoint(policy_path)
    head = policy.engine.policy.object_poses
    env = make_env({"cameras": (policy.camera,)})
    keys = ("target_cm", "target_yaw_deg", "placement_cm", "placement_yaw_deg")
    out = {}
    try:
        for task in suite_tasks("id-direct"):
            phases: dict[str, list[np.ndarray]] = defaultdict(list)
            for k in range(episodes):
                obs, info = env.reset(seed=seed + k, options={"task": task})
                expert = ScriptedExpert()
                expert.reset(get_task(task), np.random.default_rng(seed + k))
                truth = (humanize(info["target_object"]), humanize(info["placement_object"]))
                for step in range(get_task(task).time_limit):
                    if step % 4 == 0:
                        phase = "grasped" if info.get("grasped") else "before_grasp"
                        phases[phase].append(localization_error(head, obs["images"][policy.camera], obs["state"],
                                                                info, truth))
                    obs, _, terminated, truncated, info = env.step(expert.act(obs, info))
                    if terminated or truncated:
                        break
            out[task] = {phase: {**dict(zip(keys, np.round(np.median(np.stack(rows), axis=0), 2).tolist())),
                                 "frames": len(rows)} for phase, rows in sorted(phases.items())}
    finally:
        env.close()
    return out


FOUND_CM = 3.0  # a pose estimate within this of the truth counts as found
# the first stage a failed trial fails at, in task order
FAILURE_STAGES = {
    "target not found": "never grasped, and the head's target estimate was off by more than 3 cm (median over calls)",
    "grasp missed": "never grasped, with the target found",
    "destination not found": "grasped, never on the destination, whose estimate was off by more than 3 cm",
    "dropped": "grasped, let go before it was ever on the destination, which was found",
    "carried elsewhere": "held, never on the destination, which was found",
    "not released or settled": "on the destination at some point, never a success",
}


class _RecordingEnv:
    """The env, keeping the info and the end-effector state (7,) of every reset / step."""

    def __init__(self, env) -> None:
        self.env, self.infos, self.states = env, [], []

    def reset(self, *args, **kwargs):
        obs, info = self.env.reset(*args, **kwargs)
        self.infos, self.states = [info], [np.array(obs["state"])]
        return obs, info

    def step(self, action):
        out = self.env.step(action)
        self.infos.append(out[4])
        self.states.append(np.array(out[0]["state"]))
        return out

    def __getattr__(self, name):
        return getattr(self.env, name)


def failure_stage(record: dict, target_cm: float, placement_cm: float, held: list[bool]) -> str | None:
    """A trial record, the median errors of the head's estimates (cm) and the per-step held
    flags -> the stage it failed at (a FAILURE_STAGES key), None for a success."""
    if record["success"]:
        return None
    if record.get("placed"):
        return "not released or settled"
    if not record["grasped"]:
        return "target not found" if target_cm > FOUND_CM else "grasp missed"
    if placement_cm > FOUND_CM:
        return "destination not found"
    return "dropped" if any(a and not b for a, b in zip(held, held[1:])) else "carried elsewhere"


def along_policy(policy_path: str, suites: list[str], trials: int, seed: int, steps_per_chunk: int | None,
                 oracle_poses: bool = False) -> dict:
    """The eval plan rolled out by the policy -> {"stages": {suite: {stage: count}}, "trials": [...],
    "steps_per_chunk", "steps_per_chunk_from"}. steps_per_chunk None: the checkpoint's, as eval's.
    oracle_poses: the action expert reads the true poses instead of the head's estimate."""
    from intentionvla.eval.policy import steps_per_chunk_for
    from intentionvla.eval.runner import RolloutSettings, make_env, parse_suites, plan_trials, run_trial
    from intentionvla.infer.policy import CheckpointPolicy

    policy = CheckpointPolicy.from_checkpoint(policy_path)
    head = policy.engine.policy.object_poses
    if head is None:
        raise SystemExit(f"{policy_path} was built without a pose head: it estimates no poses")
    env = _RecordingEnv(make_env({"cameras": (policy.camera,)}))
    calls: list[tuple[np.ndarray, np.ndarray]] = []  # (estimate (10,), truth (10,)) per policy call
    localizer = head.localizer  # every namer's poses come from its predict

    def recorded(*args, **kwargs):
        poses = type(localizer).predict(localizer, *args, **kwargs)  # (1, 10) as the env state's layout
        truth = np.asarray(env.infos[-1]["environment_state"], dtype=np.float64)  # (10,)
        calls.append((poses[0].cpu().numpy(), truth))
        return torch.from_numpy(truth[None]).to(poses) if oracle_poses else poses

    localizer.predict = recorded
    steps_per_chunk, steps_from = steps_per_chunk_for(policy_path, steps_per_chunk)
    stages: dict[str, Counter] = defaultdict(Counter)
    rows = []
    try:
        for spec in plan_trials(parse_suites(suites), trials, seed):
            calls.clear()
            record = run_trial(policy, env, spec, RolloutSettings(steps_per_chunk=steps_per_chunk))
            error = 100 * np.median([[np.linalg.norm(e[:3] - t[:3]), np.linalg.norm(e[5:8] - t[5:8])]
                                     for e, t in calls], axis=0)  # (2,) target, placement cm
            held = [bool(info.get("grasped")) for info in env.infos]
            fed = np.zeros(2) if oracle_poses else error  # what the action expert was off by (cm)
            stage = failure_stage(record, fed[0], fed[1], held)
            stages[spec.suite][stage or "success"] += 1
            first = held.index(True) if any(held) else None  # the step the first closing held the target
            rows.append({"suite": spec.suite, "task": spec.task, "trial": spec.trial, "seed": spec.seed,
                         "success": record["success"], "stage": stage, "target_cm": round(float(error[0]), 2),
                         "placement_cm": round(float(error[1]), 2), "held_steps": sum(held), "calls": len(calls),
                         # the gripper site's height above the table when it first closed on the target
                         "grasp_height_mm": None if first is None else round(1000 * float(env.states[first][2]), 1)})
    finally:
        del localizer.predict
        env.close()
    return {"stages": {suite: dict(c) for suite, c in stages.items()}, "trials": rows,
            "steps_per_chunk": steps_per_chunk, "steps_per_chunk_from": steps_from}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--policy", required=True,
                        help="checkpoint built with object_poses, or a stage-1 one whose reasoning names a pair")
    parser.add_argument("--suites", default="id-direct,id-intention,unseen-instruction")
    parser.add_argument("--trials", type=int, default=10, help="first frames per task and suite (eval's plan)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--along-expert", type=int, default=0, metavar="N",
                        help="also: the localizer's error along N expert episodes per task, by phase")
    parser.add_argument("--along-policy", action="store_true",
                        help="also: roll the trials out with the policy and put each failure at its stage")
    parser.add_argument("--steps-per-chunk", type=int, default=None,
                        help="--along-policy: as eval's flag (default: the checkpoint's, else the whole chunk)")
    parser.add_argument("--oracle-poses", action="store_true",
                        help="--along-policy: the action expert reads the true poses, not the head's estimate")
    parser.add_argument("--blank-image", action="store_true",
                        help="name from a uniform grey image: what the instruction alone names")
    parser.add_argument("--json", default=None)
    args = parser.parse_args(argv)
    if args.oracle_poses and not args.along_policy:
        parser.error("--oracle-poses replaces the poses of the rollouts: give --along-policy too")
    os.environ.setdefault("MUJOCO_GL", "egl")
    torch.set_num_threads(1)
    report = name_first_frames(args.policy, args.suites.split(","), args.trials, args.seed, args.blank_image)
    for suite, row in report["naming"].items():
        print(f"{suite}: named right on {row['right']}/{row['trials']} first frames ({row['accuracy']:.0%}); "
              f"{row['unnameable']} trials ask for objects the policy does not know")
        for where, named in row["wrong"].items():
            print(f"    {where}  named {named}")
    print("localizer told the true objects, median error on the first frames (target cm / deg, placement cm / deg):")
    for task, row in report["localization"].items():
        print(f"    {task:20s} {row['target_cm']:5.1f} cm {row['target_yaw_deg']:5.1f} deg | "
              f"{row['placement_cm']:5.1f} cm {row['placement_yaw_deg']:5.1f} deg  ({row['frames']} frames)")
    if args.along_expert:
        report["along_expert"] = along_expert(args.policy, args.along_expert)
        print(f"along {args.along_expert} expert episodes per task, every 4th step (target cm / deg, placement cm / deg):")
        for task, phases in report["along_expert"].items():
            for phase, row in phases.items():
                print(f"    {task:20s} {phase:12s} {row['target_cm']:5.1f} cm {row['target_yaw_deg']:5.1f} deg | "
                      f"{row['placement_cm']:5.1f} cm {row['placement_yaw_deg']:5.1f} deg  ({row['frames']} frames)")
    if args.along_policy:
        report["along_policy"] = along_policy(args.policy, args.suites.split(","), args.trials, args.seed,
                                              args.steps_per_chunk, args.oracle_poses)
        report["oracle_poses"] = args.oracle_poses
        print(f"rolled out by the policy{' on the true poses' if args.oracle_poses else ''}, each failure at its "
              f"first failing stage (found: within {FOUND_CM:g} cm of the head's estimate):")
        for suite, counts in report["along_policy"]["stages"].items():
            print(f"    {suite}: " + ", ".join(f"{stage} {n}" for stage, n in sorted(counts.items())))
    if args.json:
        from intentionvla.core.atomic import write_json

        write_json(args.json, {"policy": args.policy, "seed": args.seed, "trials": args.trials, **report})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
