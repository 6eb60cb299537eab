"""Annotation speed: frames/s of each offline module, and the speed-up of the concurrent
pipeline over running the modules one after another (offline, and with a chat endpoint of
fixed latency, a local OpenAI-compatible server).

    .venv/bin/python benchmarks/annotate_speed.py [--episodes 8] [--workers 4] [--latency 0.2]

Uses simulator recordings when the recorder is available, else scripted synthetic episodes.
"""
from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", os.environ["MUJOCO_GL"])
REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tests" / "annotate"))  # synthetic data + the local chat server

from intentionvla.annotate.intention import OpenAIReasoner, TemplateReasoner  # noqa: E402
from intentionvla.annotate.pipeline import AnnotationPipeline, EpisodeData, open_dataset  # noqa: E402


def make_dataset(root: Path, episodes: int) -> tuple[Path, str]:
    """Expert recordings of phone_on_hand at 96 px, or synthetic episodes without the sim."""
    try:
        from intentionvla.sim.record import record_dataset
    except ImportError:
        from synthetic import write_synthetic_dataset

        return write_synthetic_dataset(root, episodes), "synthetic scripted episodes"
    record_dataset("train", episodes, root, seed=0, workers=1, tasks=["phone_on_hand"], image_size=96)
    return root, "simulator recording (phone_on_hand, 96 px)"


def module_speeds(root: Path) -> None:
    dataset = open_dataset(root)
    pipeline = AnnotationPipeline(root, dataset, progress=False)
    episodes = [EpisodeData(pipeline.dataset, e, "front") for e in range(dataset.num_episodes)]
    t0 = time.perf_counter()
    frames = sum(ep.num_frames() for ep in episodes)  # parquet read
    for ep in episodes:
        ep.meta(), ep.video()
    print(f"  load (parquet + video decode)   {frames / (time.perf_counter() - t0):10.0f} frames/s")
    for module in pipeline.modules():
        t0 = time.perf_counter()
        for ep in episodes:
            module.run(ep)
        print(f"  {module.name:<31} {frames / (time.perf_counter() - t0):10.0f} frames/s")


def timed_run(root: Path, reasoner_factory, concurrent: bool, workers: int) -> float:
    shutil.rmtree(root / "annotations", ignore_errors=True)
    pipeline = AnnotationPipeline(root, open_dataset(root), reasoner=reasoner_factory(),
                                  workers=workers, progress=False)
    pipeline.delta_bins()  # fitted once per dataset in both modes
    t0 = time.perf_counter()
    result = pipeline.run(concurrent=concurrent)
    assert result.summary["computed"] == 4 * pipeline.dataset.num_episodes
    return time.perf_counter() - t0


def count_frames(root: Path) -> int:
    ds = open_dataset(root)
    return sum(len(ds.episode_frames(e)["observation.state"]) for e in range(ds.num_episodes))


def compare(label: str, root: Path, reasoner_factory, workers: int) -> None:
    seq = timed_run(root, reasoner_factory, concurrent=False, workers=workers)
    con = timed_run(root, reasoner_factory, concurrent=True, workers=workers)
    n = count_frames(root)
    print(f"  {label:<31} one after another {seq:6.2f} s ({n / seq:7.0f} frames/s)   "
          f"concurrent x{workers} {con:6.2f} s ({n / con:7.0f} frames/s)   speed-up {seq / con:4.2f}x")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=8)
    ap.add_argument("--workers", type=int, default=4)
    ap.add_argument("--latency", type=float, default=0.2, help="chat endpoint latency (s)")
    args = ap.parse_args()
    from fake_openai import FakeOpenAI

    with tempfile.TemporaryDirectory() as tmp:
        root, source = make_dataset(Path(tmp) / "ds", args.episodes)
        print(f"dataset: {source}, {open_dataset(root).num_episodes} episodes, {count_frames(root)} frames")
        print("offline modules (template reasoner, sim detector), one thread:")
        module_speeds(root)
        print("pipeline:")
        compare("offline", root, TemplateReasoner, args.workers)
        with FakeOpenAI(latency=args.latency) as server:
            compare(f"chat endpoint, {args.latency * 1000:.0f} ms latency", root,
                    lambda: OpenAIReasoner(server.base_url, "bench", "k", max_in_flight=args.workers),
                    args.workers)


if __name__ == "__main__":
    main()
