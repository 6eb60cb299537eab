"""IntentionSim speed: env steps/s (physics + IK + rendering) and scripted-expert
demonstrations per minute (what `sim record` costs). Prints numbers; asserts nothing.

    MUJOCO_GL=egl .venv/bin/python benchmarks/sim_speed.py [--steps 200] [--episodes 6]
"""
from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np

from intentionvla.sim.env import IntentionSimEnv
from intentionvla.sim.expert import run_expert_episode
from intentionvla.sim.tasks import suite_tasks


def steps_per_second(env: IntentionSimEnv, steps: int) -> float:
    env.reset(seed=0, options={"task": "phone_on_hand"})
    rng = np.random.default_rng(0)
    start = time.perf_counter()
    for _ in range(steps):
        action = np.concatenate([rng.uniform(-0.01, 0.01, 6), [1.0]])
        _, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            env.reset(seed=1, options={"task": "phone_on_hand"})
    return steps / (time.perf_counter() - start)


def demos_per_minute(env: IntentionSimEnv, episodes: int) -> tuple[float, float]:
    tasks = suite_tasks("train")
    start, frames = time.perf_counter(), 0
    for i in range(episodes):
        rollout = run_expert_episode(env, tasks[i % len(tasks)], seed=i, record=True)
        frames += rollout.num_steps
    elapsed = time.perf_counter() - start
    return episodes / elapsed * 60, frames / episodes


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--steps", type=int, default=200)
    parser.add_argument("--episodes", type=int, default=6)
    args = parser.parse_args()
    configs = [
        ("no camera", {"cameras": ()}),
        ("front 224", {"cameras": ("front",)}),
        ("front 224 + gt boxes", {"cameras": ("front",), "gt_boxes": True}),
        ("front + wrist 224 + gt boxes", {"cameras": ("front", "wrist"), "gt_boxes": True}),
        ("front 224, shadows on", {"cameras": ("front",), "shadows": True}),
    ]
    print(f"{'configuration':32} {'steps/s':>8}")
    for name, kwargs in configs:
        env = IntentionSimEnv(**kwargs)
        print(f"{name:32} {steps_per_second(env, args.steps):8.1f}")
        env.close()
    env = IntentionSimEnv(cameras=("front",), gt_boxes=True)  # what the recorder uses
    rate, length = demos_per_minute(env, args.episodes)
    env.close()
    print(f"expert demos/min (front 224 + gt boxes, one process): {rate:.1f} (mean {length:.0f} steps/episode)")


if __name__ == "__main__":
    main()
