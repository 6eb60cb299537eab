"""End-effector projection, box repair and the detectors."""
import json
import shutil

import numpy as np
import pyarrow.parquet as pq
import pytest

from intentionvla.annotate.spatial import (
    Florence2Detector, project_end_effector, make_detector, parse_calibration,
    repair_boxes, valid_boxes)
from intentionvla.annotate.pipeline import AnnotationPipeline, open_dataset
from intentionvla.core.projection import project_points

from annotate_synthetic import look_at_calibration
from tiny_florence import build_tiny_florence, expected_box


def test_projection_matches_constructed_pixels():
    calib = look_at_calibration([1.0, 0.0, 0.5], [0.0, 0.0, 0.0], width=64, height=48)
    K, R, t = (np.asarray(calib[k]) for k in ("K", "R", "t"))
    rng = np.random.default_rng(0)
    uv_true = rng.uniform([0, 0], [64, 48], (50, 2))
    depth = rng.uniform(0.3, 2.0, 50)
    cam = np.linalg.solve(K, np.c_[uv_true, np.ones(50)].T).T * depth[:, None]  # rays at depth
    world = (cam - t) @ R  # inverse of x_cam = R x + t
    uv, in_view = project_points(calib, world)
    np.testing.assert_allclose(uv, uv_true, atol=1e-9)
    assert in_view.all()


def test_out_of_view_is_marked_not_invented():
    calib = look_at_calibration([1.0, 0.0, 0.5], [0.0, 0.0, 0.0])
    points = np.array([[0.0, 0.0, 0.0],  # the look-at point: image centre
                       [2.0, 0.0, 0.5],  # behind the camera
                       [0.0, 5.0, 0.0]])  # far to the side
    uv, in_view = project_end_effector(points, calib)
    assert in_view.tolist() == [True, False, False]
    np.testing.assert_allclose(uv[0], [32, 24], atol=1e-4)
    assert np.isnan(uv[1:]).all()


def test_calibration_errors_name_the_problem():
    with pytest.raises(ValueError, match="no camera 'wrist'"):
        parse_calibration('{"front": {}}', "wrist")
    with pytest.raises(ValueError, match=r"lacks \['K'"):
        parse_calibration({"front": {"width": 1, "height": 1, "R": [], "t": []}}, "front")


def moving_box(T=30):
    """A 10x8 box sliding right by 1 px per frame in a 64x48 image."""
    x = np.arange(T, dtype=np.float32) + 5
    return np.stack([x, np.full(T, 10.0), x + 10, np.full(T, 18.0)], axis=1)


def test_interpolation_fills_synthetic_gaps():
    truth = moving_box()
    boxes = truth.copy()
    boxes[[3, 4, 5]] = np.nan            # missed detections
    boxes[10] = [70, 10, 80, 18]         # outside the 64x48 image
    boxes[15] = [40, 30, 30, 40]         # degenerate (x2 < x1)
    boxes[20] = truth[20] + [30, 20, 30, 20]  # an implausible one-frame jump
    boxes[0] = np.nan                    # before the first valid frame: held constant
    fixed, interp = repair_boxes(boxes, 64, 48)
    assert sorted(np.flatnonzero(interp)) == [0, 3, 4, 5, 10, 15, 20]
    np.testing.assert_allclose(fixed[1:], truth[1:], atol=1e-5)  # linear motion is recovered
    np.testing.assert_allclose(fixed[0], truth[1])


def test_genuine_motion_is_not_a_jump_and_nothing_valid_stays_nan():
    fast = moving_box() * [1, 1, 1, 1]
    fast[:, [0, 2]] += np.arange(30)[:, None]  # 2 px / frame: smooth, so valid
    assert valid_boxes(np.clip(fast, 0, 64), 64, 48).sum() >= 25
    fixed, interp = repair_boxes(np.full((5, 4), np.nan), 64, 48)
    assert np.isnan(fixed).all() and not interp.any()


def test_make_detector_errors():
    with pytest.raises(ValueError, match="--detector-path"):
        make_detector("florence2")
    with pytest.raises(ValueError, match="unknown detector"):
        make_detector("yolo")
    with pytest.raises(FileNotFoundError, match="config.json"):
        Florence2Detector("/nonexistent")


def test_florence2_detector_on_tiny_local_model(tmp_path, recorded):
    """A tiny Florence-2 trained to ground "phone" at one box, run by the pipeline on a
    recording every 4th frame: the frames in between are interpolated and counted."""
    dataset = open_dataset(recorded)
    video = dataset.episode_video(0, "front")
    h, w = video.shape[1:3]
    path = build_tiny_florence(tmp_path / "florence", list(video[::20]), "phone")
    detector = Florence2Detector(path, batch_size=4, stride=4)
    boxes = detector.detect_images(list(video[:3]), "phone")
    np.testing.assert_array_equal(boxes, np.tile(expected_box(w, h), (3, 1)))

    root = tmp_path / "ds"
    shutil.copytree(recorded, root, ignore=shutil.ignore_patterns("annotations"))
    result = AnnotationPipeline(root, open_dataset(root), detector=detector, progress=False).run()
    lengths = [len(dataset.episode_frames(e)["observation.state"]) for e in range(dataset.num_episodes)]
    assert result.summary["interpolated"] == sum(n - len(range(0, n, 4)) for n in lengths)
    rows = pq.read_table(result.sidecar).to_pylist()
    np.testing.assert_allclose([r["target_box"] for r in rows], np.tile(expected_box(w, h), (len(rows), 1)))
    assert json.loads(result.provenance.read_text())["detector"] == "florence2"
