"""Do frozen MobileNetV2 features locate the target? Held-out ridge probes (one per task)
of the target's position relative to the gripper, from each depth of the trunk, and the
trained object localizer (model.object_poses.localizer) on the stride-8 block alone (rung 1's) and
refined in the stride-4 block (the policy's object_poses head).

    .venv/bin/python benchmarks/vision_probe.py [--dataset outputs/ladder/dataset] [--every 4] [--threads 2]
        [--localizer-steps 1500] [--no-ridge] [--hri 20]

Every `--every`-th frame of every episode; every 6th episode is held out. Prints, per
block (stride 4, 8, 16, 32), the held-out RMSE (cm, x / y / z) of a probe on the flattened map
(random projection to 2,048) and on spatial-softmax keypoints, beside the spread of the
target (predicting the mean scores the spread); then each localizer's held-out errors
(image position in pixels, target and placement position in cm, yaws in degrees), overall
and per task.
Rung 1 of the ladder needs about 1 cm.
`--hri N`: the object_poses localizer also finds the objects on the first frames of N
episodes of each HRI task (a person's hand, not the training hand model), told the task
phone_on_hand; the median error of the phone and of the person's hand (cm).
"""
from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch

from intentionvla.data.lerobot_v3 import LeRobotV3Dataset
from intentionvla.model.object_poses.localizer import FINE_MAP_CHANNELS, FINE_MAP_LAYER, ObjectLocalizer, pack_maps, pose_maps
from intentionvla.model.object_poses import image_positions
from intentionvla.model.vision import pretrained_mobilenet_v2

BLOCKS = {FINE_MAP_LAYER: "stride 4, 24 ch", 6: "stride 8, 32 ch", 13: "stride 16, 96 ch", 16: "stride 32, 160 ch", 18: "stride 32, 1280 ch"}


def per_task_ridge(x: np.ndarray, y: np.ndarray, tasks: np.ndarray, test: np.ndarray, lam: float) -> np.ndarray:
    """Held-out RMSE (cm) of one ridge regression per task (the target is the task's)."""
    x = (x - x[~test].mean(0)) / (x[~test].std(0) + 1e-6)
    pred = np.zeros_like(y)
    for task in np.unique(tasks):
        rows, train = tasks == task, (tasks == task) & ~test
        a = x[train]
        w = np.linalg.solve(a.T @ a + lam * np.eye(a.shape[1]), a.T @ (y[train] - y[train].mean(0)))
        pred[rows] = x[rows] @ w + y[train].mean(0)
    return np.sqrt(((pred[test] - y[test]) ** 2).mean(0)) * 100


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--dataset", default="outputs/ladder/dataset", help="a recording with a front camera and "
                    "observation.environment_state (what `intentionvla ladder` records)")
    ap.add_argument("--every", type=int, default=4)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--lam", type=float, default=100.0)
    ap.add_argument("--localizer-steps", type=int, default=1500, help="0: skip the localizer")
    ap.add_argument("--no-ridge", action="store_true", help="skip the per-block ridge probes")
    ap.add_argument("--hri", type=int, default=0, help="score the localizer on N first frames per HRI task")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    if not (Path(args.dataset) / "meta" / "info.json").is_file():
        print(f"no dataset at {args.dataset}: record one (`intentionvla ladder --out outputs/ladder`) or pass --dataset")
        return
    ds, encoder = LeRobotV3Dataset(args.dataset), pretrained_mobilenet_v2()
    maps: dict[int, list[torch.Tensor]] = {b: [] for b in BLOCKS}
    targets, episodes, tasks, envs, states, pixels = [], [], [], [], [], []
    for e in range(ds.num_episodes):
        frames = ds.episode_frames(e)
        video = ds.episode_video(e, "front")[::args.every]
        env, state = frames["observation.environment_state"][::args.every], frames["observation.state"][::args.every]
        envs.append(env), states.append(state)
        pixels.append(image_positions(env, ds.episode_meta(e)["calibration"]["front"]))
        x = (torch.from_numpy(video).permute(0, 3, 1, 2).float() / 255 - encoder.mean) / encoder.std
        with torch.no_grad():
            for i, block in enumerate(encoder.features[:max(BLOCKS) + 1]):
                x = block(x)
                if i in maps:
                    maps[i].append(x)
        targets.append(env[:, :3] - state[:, :3])
        episodes += [e] * len(video)
        tasks += [ds.episode_meta(e)["task_id"]] * len(video)
    y, tasks = np.concatenate(targets), np.array(tasks)
    test = np.array(episodes) % 6 == 0
    print(f"{len(y)} frames, {int(test.sum())} held out; target spread (cm, x/y/z): {np.round(y[test].std(0) * 100, 2)}")
    for block, name in ({} if args.no_ridge else BLOCKS).items():
        f = torch.cat(maps[block])  # (S, C, h, w)
        s, c, h, w = f.shape
        projection = torch.randn(c * h * w, 2048, generator=torch.Generator().manual_seed(0)) / np.sqrt(c * h * w)
        flat = (f.flatten(1) @ projection).numpy()
        heat = torch.softmax(f.flatten(2), -1).view(s, c, h, w)
        keypoints = torch.cat([(heat.sum(2) * torch.linspace(-1, 1, w)).sum(-1),
                               (heat.sum(3) * torch.linspace(-1, 1, h)).sum(-1)], 1).numpy()
        print(f"block {block:2d} ({name}, {h}x{w}): flat {np.round(per_task_ridge(flat, y, tasks, test, args.lam), 2)} "
              f"keypoints {np.round(per_task_ridge(keypoints, y, tasks, test, args.lam), 2)} cm")
    if args.localizer_steps:
        coarse = torch.cat(maps[6])  # (S, 32, g, g)
        packed = pack_maps(coarse, torch.cat(maps[FINE_MAP_LAYER]))  # (S, g*g, 128): the policy's pose maps
        for name, tokens, fine in (("stride-8 block (rung 1)", coarse.flatten(2).transpose(1, 2), 0),
                                   ("refined in the stride-4 block (object_poses)", packed, FINE_MAP_CHANNELS)):
            localizer = localizer_probe(name, tokens, fine, np.concatenate(states), tasks,
                                        np.concatenate(envs), np.concatenate(pixels),
                                        ds.episode_meta(0)["calibration"]["front"], test, args.localizer_steps)
        if args.hri:
            hri_errors(localizer, encoder, sorted(set(tasks)), ds.episode_video(0, "front").shape[1], args.hri)


def hri_errors(localizer: ObjectLocalizer, encoder, task_names: list[str], image_size: int, episodes: int) -> None:
    """The localizer, told phone_on_hand, on the first frames of the HRI tasks' episodes."""
    from intentionvla.sim.env import IntentionSimEnv

    env = IntentionSimEnv(image_size=image_size)
    selector = torch.eye(len(task_names))[[task_names.index("phone_on_hand")] * episodes]
    for task in ("phone_on_real_hand", "phone_on_moving_hand"):
        frames, states, truth = [], [], []
        for seed in range(episodes):
            obs, info = env.reset(seed=10_000 + seed, options={"task": task})
            frames.append(obs["images"]["front"]), states.append(obs["state"]), truth.append(info["environment_state"])
        with torch.no_grad():
            pred = localizer(pose_maps(encoder, np.stack(frames)), torch.from_numpy(np.stack(states)), selector).env
        true = torch.from_numpy(np.stack(truth).astype(np.float32))
        phone = (pred[:, 0:3] - true[:, 0:3]).norm(dim=-1) * 100
        hand = (pred[:, 5:7] - true[:, 5:7]).norm(dim=-1) * 100
        print(f"  {task}, {episodes} first frames: median phone {phone.median():.2f} cm (3D), person's hand "
              f"{hand.median():.2f} cm (x, y; {int((hand < 2).sum())} of {episodes} within 2 cm)")


def localizer_probe(name: str, image: torch.Tensor, fine_channels: int, state: np.ndarray, tasks: np.ndarray,
                    env: np.ndarray, pixels: np.ndarray, calibration: dict, test: np.ndarray, steps: int,
                    batch: int = 128) -> ObjectLocalizer:
    """Train a localizer on the kept episodes' maps (S, T, C); print its held-out errors; -> it."""
    names = sorted(set(tasks))
    task = torch.eye(len(names))[[names.index(t) for t in tasks]]  # the selector: the task one-hot
    state_t, env_t, pixels_t = (torch.from_numpy(np.asarray(a, np.float32)) for a in (state, env, pixels))
    train, held = torch.from_numpy(np.flatnonzero(~test)), torch.from_numpy(np.flatnonzero(test))
    torch.manual_seed(0)
    localizer = ObjectLocalizer(image.shape[1], image.shape[2], len(names), fine_channels=fine_channels)
    localizer.set_statistics(state[~test], env[~test])
    localizer.set_camera(calibration)
    opt = torch.optim.AdamW(localizer.parameters(), 1e-3, weight_decay=1e-4)
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, 1e-3, total_steps=steps, pct_start=0.05)
    for _ in range(steps):
        j = train[torch.randint(len(train), (batch,))]
        loss = localizer.loss(image[j].float(), state_t[j], task[j], env_t[j], pixels_t[j])
        opt.zero_grad()
        loss.backward()
        opt.step()
        sched.step()
    localizer.eval()
    with torch.no_grad():
        out = localizer(image[held].float(), state_t[held], task[held])
        keypoints, pred = out.keypoints, out.env
    px = ((keypoints - pixels_t[held]) * localizer.image_size / 2).norm(dim=-1)  # (H, 2)
    rmse = ((pred - env_t[held]) ** 2).mean(0).sqrt() * 100
    spread = env_t[held].std(0) * 100

    def yaw_error(offset: int) -> torch.Tensor:  # degrees, (H,)
        d = torch.atan2(pred[:, offset + 1], pred[:, offset]) - torch.atan2(env_t[held, offset + 1], env_t[held, offset])
        return torch.rad2deg(torch.atan2(torch.sin(d), torch.cos(d)).abs() / 2)

    target_cm = (pred[:, 0:3] - env_t[held, 0:3]).norm(dim=-1) * 100
    place_cm = (pred[:, 5:7] - env_t[held, 5:7]).norm(dim=-1) * 100
    print(f"localizer, {name} ({steps} steps): held-out median image error target {px[:, 0].median():.2f} px, "
          f"placement {px[:, 1].median():.2f} px; RMSE cm target x/y/z {rmse[0:3].numpy().round(2)} (spread "
          f"{spread[0:3].numpy().round(2)}), placement x/y {rmse[5:7].numpy().round(2)} (spread "
          f"{spread[5:7].numpy().round(2)}); median yaw error target {yaw_error(3).median():.1f} deg, placement "
          f"{yaw_error(8).median():.1f} deg")
    held_tasks = tasks[test]
    for t in names:
        rows = torch.from_numpy(held_tasks == t)
        print(f"  {t:20s} median target {target_cm[rows].median():.2f} cm (3D) / {yaw_error(3)[rows].median():.1f} deg, "
              f"placement {place_cm[rows].median():.2f} cm (x, y) / {yaw_error(8)[rows].median():.1f} deg")
    return localizer

if __name__ == "__main__":
    main()
