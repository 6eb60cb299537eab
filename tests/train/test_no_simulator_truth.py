"""The default recipe trains on what a real LeRobot dataset carries: a recording with its
simulator truth (`observation.environment_state`) deleted from the data and info.json is
annotated, trained in both stages with the demo's settings and rolled out once."""
from __future__ import annotations

import json

import pyarrow.parquet as pq
import pytest

from intentionvla.model.object_poses import ENV_STATE_KEY

TASKS = ["phone_on_hand", "rag_on_hand"]


def _strip_simulator_truth(root) -> None:
    """Delete observation.environment_state everywhere a LeRobot v3.0 dataset names it."""
    for path in (root / "data").rglob("*.parquet"):
        table = pq.read_table(path)
        pq.write_table(table.drop_columns([c for c in table.column_names if c.startswith(ENV_STATE_KEY)]), path)
    for path in (root / "meta" / "episodes").rglob("*.parquet"):
        table = pq.read_table(path)
        pq.write_table(table.drop_columns([c for c in table.column_names if ENV_STATE_KEY in c]), path)
    info = json.loads((root / "meta" / "info.json").read_text())
    del info["features"][ENV_STATE_KEY]
    (root / "meta" / "info.json").write_text(json.dumps(info, indent=2))
    stats = root / "meta" / "stats.json"
    if stats.is_file():
        data = json.loads(stats.read_text())
        data.pop(ENV_STATE_KEY, None)
        stats.write_text(json.dumps(data))


@pytest.mark.slow
def test_the_demo_recipe_trains_and_acts_without_simulator_truth(tmp_path):
    from intentionvla.annotate.pipeline import AnnotationPipeline, open_dataset
    from intentionvla.cli import main
    from intentionvla.eval.runner import evaluate
    from intentionvla.sim.record import record_dataset

    root = tmp_path / "dataset"
    record_dataset("train", 1, root, seed=0, tasks=TASKS, appearances="varied")
    _strip_simulator_truth(root)
    assert ENV_STATE_KEY not in json.loads((root / "meta" / "info.json").read_text())["features"]
    assert not [c for c in pq.read_table(next((root / "data").rglob("*.parquet"))).column_names if "environment" in c]

    AnnotationPipeline(root, open_dataset(root), workers=1, progress=False).run()
    # the default recipe by name, its steps cut to a few
    assert main(["train", "--config", "demo", "--dataset", str(root), "--out", str(tmp_path / "run"),
                 "--stage1-steps", "2", "--stage1-batch-size", "2", "--stage2-steps", "2", "--stage2-batch-size", "4",
                 "--stage2-warmup-steps", "0", "--no-progress"]) == 0
    saved = json.loads((tmp_path / "run" / "policy" / "config.json").read_text())["extra"]["train"]
    assert saved["pose_labels"] == "annotation"  # the default recipe: the sidecar's poses, never the simulator's
    results = evaluate(str(tmp_path / "run" / "policy"), "hri-static", 1, progress=False, max_steps=16)
    assert results["suites"]["hri-static"]["trials"] == 1  # one rollout, acted on the image alone
