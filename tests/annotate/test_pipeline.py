"""The pipeline over LeRobot v3.0 datasets: sidecar, provenance, caches, resume after a
kill, the OpenAI reasoner through the pipeline, the CLI and the stage-1 renderer."""
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from intentionvla.annotate.formats import (
    reasoning_for, render_stage1_samples)
from intentionvla.annotate.intention import OpenAIReasoner, ResponseCache
from intentionvla.core.atomic import TMP_MARK
from intentionvla.core.grammar import is_compact, named_pair
from intentionvla.core.policy_types import STAGE1_FORMATS
from intentionvla.core.prompts import prompt_for
from intentionvla.annotate.pipeline import AnnotationPipeline, open_dataset

from fake_openai import GOOD_REPLY, FakeOpenAI
from annotate_synthetic import write_synthetic_dataset

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture
def synthetic(tmp_path) -> Path:
    return write_synthetic_dataset(tmp_path / "ds", episodes=3)


def keys_of(root: Path) -> list[tuple[int, int]]:
    t = pq.read_table(root / "annotations" / "reasoning.parquet", columns=["episode_index", "frame_index"])
    return list(zip(t["episode_index"].to_pylist(), t["frame_index"].to_pylist()))


def expected_keys(root: Path) -> list[tuple[int, int]]:
    ds = open_dataset(root)
    return [(e, i) for e in range(ds.num_episodes) for i in range(len(ds.episode_frames(e)["observation.state"]))]


def test_sidecar_rows_provenance_and_resume(synthetic):
    first = AnnotationPipeline(synthetic, open_dataset(synthetic), workers=3, progress=False).run()
    s = first.summary
    assert keys_of(synthetic) == expected_keys(synthetic) and s["frames"] == 165
    assert s["computed"] == 12 and s["resumed"] == 0 and s["reasoner_calls"] == 0
    assert s["out_of_view"] == 3 * 7  # the carry leaves the camera's view (see synthetic.py)
    rows = pq.read_table(first.sidecar).to_pylist()
    assert all(len(json.loads(r["intention_chain"])) == 4 for r in rows)
    assert all(r["reasoner"] == "template" and r["prompt_version"] == "template_v1" for r in rows)
    assert all(is_compact(r["compact_reasoning"]) for r in rows)
    assert all(0 <= t < 16 for r in rows for t in r["delta_tokens"])
    out = [r for r in rows if not r["ee_in_view"]]
    assert out and all(np.isnan(r["ee_uv"]).all() for r in out)
    prov = json.loads(first.provenance.read_text())
    assert prov["reasoner"] == "template" and prov["detector"] == "sim" and "calibration" in prov["calibration"]
    # A second run reuses everything and writes the same sidecar.
    before, written = first.sidecar.read_bytes(), first.sidecar.stat().st_mtime_ns
    second = AnnotationPipeline(synthetic, open_dataset(synthetic), progress=False).run()
    assert second.summary["resumed"] == 12 and second.summary["computed"] == 0
    assert second.sidecar.read_bytes() == before
    # not even rewritten: the stage-2 caches' fingerprints read its mtime, so a rewrite recomputed them
    assert second.sidecar.stat().st_mtime_ns == written
    # Changing one module's setting recomputes only that module.
    third = AnnotationPipeline(synthetic, open_dataset(synthetic), horizon=3, progress=False).run()
    assert third.summary["computed"] == 3 and third.summary["resumed"] == 9


def test_interpolated_boxes_are_counted(synthetic):
    # Missed detections on 4 frames of every episode (a detector that drops frames).
    from intentionvla.annotate.spatial import SimDetector

    class GappySim(SimDetector):
        name = "sim-gappy"

        def detect(self, episode, phrase, object_name):
            boxes = super().detect(episode, phrase, object_name)
            boxes[5:9] = np.nan
            return boxes

    result = AnnotationPipeline(synthetic, open_dataset(synthetic), detector=GappySim(), progress=False).run()
    assert result.summary["interpolated"] == 3 * 4
    rows = pq.read_table(result.sidecar).to_pylist()
    assert all(np.isfinite(r["target_box"]).all() for r in rows)


def test_openai_reasoner_through_pipeline_uses_cache(synthetic):
    with FakeOpenAI() as server:
        def reasoner():
            return OpenAIReasoner(server.base_url, "fake-4o", "k", backoff=0.01, timeout=5,
                                  cache=ResponseCache(synthetic / "annotations" / "reasoner_cache.jsonl"))
        s = AnnotationPipeline(synthetic, open_dataset(synthetic), reasoner=reasoner(), progress=False).run().summary
        assert s["reasoner_calls"] == 3 and s["cache_hits"] == 0  # one chain per episode
        # Drop the module cache: the replies come from the response cache.
        for f in (synthetic / "annotations" / "cache" / "intention").iterdir():
            f.unlink()
        s = AnnotationPipeline(synthetic, open_dataset(synthetic), reasoner=reasoner(), progress=False).run().summary
        assert s["reasoner_calls"] == 0 and s["cache_hits"] == 3
    assert len(server.requests) == 3
    rows = pq.read_table(synthetic / "annotations" / "reasoning.parquet").to_pylist()
    assert {r["intention_summary"] for r in rows} == {GOOD_REPLY["summary"]}
    assert {r["reasoner"] for r in rows} == {"openai:fake-4o"}


def cli(args, **kw):
    env = {**os.environ, "FAKE_KEY": "sk-test"}
    return subprocess.Popen([sys.executable, "-m", "intentionvla.annotate.cli", *map(str, args)],
                            cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, **kw)


def test_resume_after_kill_never_duplicates_or_drops(tmp_path, recorded):
    root = tmp_path / "ds"
    shutil.copytree(recorded, root, ignore=shutil.ignore_patterns("annotations"))
    episodes = open_dataset(root).num_episodes
    cache_dir = root / "annotations" / "cache" / "intention"
    with FakeOpenAI(latency=1.0) as server:
        args = [root, "--reasoner", "openai", "--base-url", server.base_url, "--model", "fake-4o",
                "--api-key-env", "FAKE_KEY", "--workers", "1", "--max-in-flight", "1", "--no-progress"]
        def finished() -> int:  # cache entries written (a write killed part-way leaves its temp file)
            return sum(TMP_MARK not in p.name for p in cache_dir.glob("*.json"))

        proc = cli(args)
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and not finished():
            time.sleep(0.05)
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        done_before = finished()
        assert 1 <= done_before < episodes, "the run should be killed part-way"
        assert not (root / "annotations" / "reasoning.parquet").exists()
        proc = cli([*args, "--json", tmp_path / "summary.json"])
        _, err = proc.communicate(timeout=120)
        assert proc.returncode == 0, err.decode()
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["resumed"] >= done_before
    assert summary["reasoner_calls"] + summary["cache_hits"] == episodes - done_before
    assert len(server.requests) <= episodes + 1  # at most the request in flight at the kill repeats
    keys = keys_of(root)
    assert keys == expected_keys(root) and len(set(keys)) == len(keys) == summary["frames"]
    for k in ("frames", "annotated", "interpolated", "out_of_view", "reasoner_calls", "cache_hits"):
        assert isinstance(summary[k], int)


def test_cli_errors_are_clear(tmp_path, synthetic):
    from intentionvla.annotate.cli import main

    with pytest.raises(FileNotFoundError, match="not a LeRobot v3.0 dataset"):
        main([str(tmp_path / "missing")])
    with pytest.raises(ValueError, match="needs --model"):
        main([str(synthetic), "--reasoner", "openai", "--base-url", "http://127.0.0.1:9/v1"])
    with pytest.raises(ValueError, match="--detector-path"):
        main([str(synthetic), "--detector", "florence2"])


def test_stage1_samples_and_ablation_switches(synthetic):
    AnnotationPipeline(synthetic, open_dataset(synthetic), progress=False).run()
    full = render_stage1_samples(synthetic)
    assert len(full) == 165 * 3 and {s.kind for s in full} == set(STAGE1_FORMATS)
    for kind in STAGE1_FORMATS:
        kept = render_stage1_samples(synthetic, drop=[kind])
        assert len(kept) == 165 * 2 and kind not in {s.kind for s in kept}
    with pytest.raises(ValueError, match="cannot drop formats"):
        render_stage1_samples(synthetic, drop=["actions"])
    ecot_samples = render_stage1_samples(synthetic, formats=["ecot"])  # the ecot baseline's stage 1
    assert len(ecot_samples) == 165 and ecot_samples[0].prompt == prompt_for("ecot", "I want to call my friend (0)")
    spatial = [s for s in full if s.kind == "spatial"]
    assert all(s.target.startswith("Put the phone in the hand.") and " actions " in s.target for s in spatial)
    assert any("gripper out of view." in s.target for s in spatial)
    assert any(s.target.count("(") == 1 and "phone [" in s.target for s in spatial)
    compact = reasoning_for(synthetic, "compact")
    assert len(compact) == 165 and compact[(0, 0)] == "phone to hand: move forward left down to phone"  # the pair leads
    ecot = reasoning_for(synthetic, "ecot")
    assert ecot[(1, 3)].startswith('1. The user says: "I want to call my friend (1)"') and "actions" in ecot[(1, 3)]
    assert ecot[(1, 3)].endswith("\n" + compact[(1, 3)])  # the chain ends with the paired move
    assert named_pair(ecot[(1, 3)]) == ("phone", "hand")  # whose pair ECoT's pose head locates
    sample = full[0]
    assert sample.prompt == prompt_for(sample.kind, "I want to call my friend (0)")


def test_episode_objects_are_the_first_and_last_object_the_reasoning_names(tmp_path):
    """object_poses' labels: per episode the object it moves and where it goes, from the
    order the compact reasoning names them; an episode naming one object is refused."""
    import pyarrow as pa

    from intentionvla.annotate.formats import episode_objects
    from intentionvla.core.atomic import write_parquet

    texts = {0: ["move left to phone", "stay at phone", "move up to charger"],
             1: ["move forward to pencil box", "move right to hand", "stay at hand"]}
    rows = [{"episode_index": e, "frame_index": i, "compact_reasoning": t}
            for e, ts in texts.items() for i, t in enumerate(ts)]
    (tmp_path / "annotations").mkdir()
    write_parquet(tmp_path / "annotations" / "reasoning.parquet", pa.Table.from_pylist(rows[::-1]))
    assert episode_objects(tmp_path) == {0: ("phone", "charger"), 1: ("pencil box", "hand")}
    rows.append({"episode_index": 2, "frame_index": 0, "compact_reasoning": "move down to rag"})
    write_parquet(tmp_path / "annotations" / "reasoning.parquet", pa.Table.from_pylist(rows))
    with pytest.raises(ValueError, match=r"episode\(s\) \[2\] names one object only"):
        episode_objects(tmp_path)
