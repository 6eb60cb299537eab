"""Annotation of real simulator data: projection against segmentation ground truth, and
the whole pipeline on a recording."""
import json

import numpy as np
import pyarrow.parquet as pq
import pytest

from intentionvla.annotate.formats import reasoning_for, render_stage1_samples
from intentionvla.core.projection import project_points
from intentionvla.annotate.pipeline import AnnotationPipeline, open_dataset


def test_projected_objects_fall_in_their_segmentation_boxes():
    env_mod = pytest.importorskip("intentionvla.sim.env")
    env = env_mod.IntentionSimEnv(image_size=96, gt_boxes=True)
    try:
        for seed in range(3):
            _, info = env.reset(seed=seed, options={"task": "phone_on_hand"})
            calib = info["calibration"]["front"]
            for name in info["object_names"]:
                box = info["gt_boxes"][name]
                if not np.isfinite(box).all():
                    continue
                centre = info["object_poses"][name][None, :3]
                uv, in_view = project_points(calib, centre)
                assert in_view[0]
                assert box[0] - 1 <= uv[0, 0] <= box[2] + 1 and box[1] - 1 <= uv[0, 1] <= box[3] + 1, (name, uv, box)
    finally:
        env.close()


def test_pipeline_on_a_recording(recorded):
    ds = open_dataset(recorded)
    result = AnnotationPipeline(recorded, ds, workers=2, progress=False).run()
    s = result.summary
    lengths = [len(ds.episode_frames(e)["observation.state"]) for e in range(ds.num_episodes)]
    assert s["frames"] == sum(lengths) and s["episodes"] == ds.num_episodes
    rows = pq.read_table(result.sidecar).to_pylist()
    assert [(r["episode_index"], r["frame_index"]) for r in rows] == [
        (e, i) for e, n in enumerate(lengths) for i in range(n)]
    for e in range(ds.num_episodes):
        meta = ds.episode_meta(e)
        ep = [r for r in rows if r["episode_index"] == e]
        assert json.loads(ep[0]["intention_chain"])[0].endswith(f'"{meta["instruction"]}"')
        assert ep[0]["compact_reasoning"].endswith(" phone")
        # While the phone is held, the projected gripper lies on the phone's gt box.
        held = [r for r in ep if r["grasped"] and r["ee_in_view"] and not r["box_interpolated"]][:10]
        for r in held:
            x1, y1, x2, y2 = r["target_box"]
            u, v = r["ee_uv"]
            assert x1 - 6 <= u <= x2 + 6 and y1 - 6 <= v <= y2 + 6, (r["frame_index"], r["ee_uv"], r["target_box"])
        if held:
            assert ep[-1]["compact_reasoning"].endswith(" hand")
        # the placement's box is detected too: the recorded segmentation box of the hand
        assert {r["placement_name"] for r in ep} == {meta["placement_object"].replace("_", " ")}
        gt = np.asarray(ds.episode_frames(e)["observation.gt_boxes"], dtype=np.float32)
        hand = gt[:, list(meta["object_names"]).index(meta["placement_object"])]
        seen = np.isfinite(hand).all(axis=1)
        assert seen.any() and np.allclose(np.asarray([r["placement_box"] for r in ep])[seen], hand[seen], atol=0.5)
    samples = render_stage1_samples(recorded, drop=["intention"])
    assert len(samples) == 2 * s["frames"]
    assert len(reasoning_for(recorded, "compact")) == s["frames"]
