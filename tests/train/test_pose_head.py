"""The object_poses localizer refined on the policy's own rollouts (train.pose_head): the
frames a rollout keeps carry the simulator's true poses, and the refinement changes the
localizer and nothing else."""
from __future__ import annotations

import dataclasses
import json
import shutil

import numpy as np
import pytest
import torch
from safetensors import safe_open
from safetensors.torch import save_file

from intentionvla.sim.record import record_dataset
from intentionvla.sim.tasks import suite_tasks
from intentionvla.train.recipe import RECIPES

TASKS = suite_tasks("id-direct")


# the tiny recipe with the pose head, its localizer refined on one rollout per task
REFINED_TINY = dataclasses.replace(RECIPES["tiny"], stage1_batch_size=2, object_poses=True,
                                   pose_labels="environment_state", refine_localizer=True, refine_trials=1,
                                   refine_steps=2)


@pytest.fixture(scope="module")
def poses_policy(tmp_path_factory):
    """(dataset, stage-2 checkpoint, ladder dir): the ladder's full rung with object_poses
    and its localizer refined on its own rollouts, tiny and barely trained (one rollout per
    in-distribution task to refine on, one static-hand rollout to evaluate)."""
    from intentionvla.ladder.run import LadderConfig, run_ladder

    root = tmp_path_factory.mktemp("pose-frames")
    dataset = root / "dataset"
    record_dataset("train", 1, dataset, seed=0, cameras=("front",), image_size=64, tasks=TASKS)
    cfg = LadderConfig(out=str(root / "ladder"), dataset=str(dataset), rungs=["full"], config="tiny",
                       recipe=REFINED_TINY, trials=1, suites=["hri-static"], workers=1, progress=False, max_steps=8)
    report = run_ladder(cfg)
    return dataset, root / "ladder" / "full-stage2", root / "ladder", report


@pytest.fixture(scope="module")
def frames_file(poses_policy, tmp_path_factory):
    from intentionvla.eval.pose_frames import collect_pose_frames

    out = tmp_path_factory.mktemp("frames") / "frames.safetensors"
    summary = collect_pose_frames(poses_policy[1], ["id-direct"], 1, 1, 4, out, max_steps=8, progress=False)
    return out, summary


def test_the_ladder_evaluates_the_refined_policy(poses_policy):
    from intentionvla.model import load_policy

    _, stage2, ladder, report = poses_policy
    refined = load_policy(ladder / "full")
    assert refined.extra["stage"] == "localizer" and refined.extra["init"] == str(stage2)
    assert refined.extra["localizer"]["rollout_frames"] > 0
    assert (ladder / "full-rollout-poses.safetensors").is_file()
    times = json.loads((ladder / "full-train.json").read_text())
    assert {"stage1_s", "stage2_s", "collect_poses_s", "localizer_s"} <= set(times)
    assert report["rungs"]["full"]["trials"] == 1


def test_collected_frames_hold_the_true_poses_of_the_kept_steps(poses_policy, frames_file):
    from intentionvla.eval.runner import make_env, parse_suites, plan_trials
    from intentionvla.model import load_policy

    path, summary = frames_file
    rollouts = len(plan_trials(parse_suites(["id-direct"]), 1, 1))
    assert summary["rollouts"] == rollouts and summary["frames"] == rollouts * 3  # steps 0, 4, 8 of each
    head = load_policy(poses_policy[1]).policy.object_poses
    with safe_open(str(path), framework="pt") as f:
        maps, env_state, objects = f.get_tensor("maps"), f.get_tensor("env_state"), f.get_tensor("objects")
        calibration = json.loads(f.metadata()["calibration"])
    assert maps.dtype == torch.float16 and maps.shape[0] == summary["frames"]
    assert calibration["width"] > 0 and len(calibration["K"]) == 3
    # the first kept frame of the first rollout is its reset: the truth and objects of that scene
    spec = plan_trials(parse_suites(["id-direct"]), 1, 1)[0]
    env = make_env({"cameras": ("front",)})
    obs, info = env.reset(seed=spec.seed, options={"task": spec.task, "instruction": spec.instruction,
                                                    "instruction_kind": spec.instruction_kind})
    env.close()
    np.testing.assert_allclose(env_state[0].numpy(), info["environment_state"], atol=1e-6)
    assert [head.objects[i] for i in objects[0]] == [info["target_object"].replace("_", " "),
                                                     info["placement_object"].replace("_", " ")]
    torch.testing.assert_close(maps[0].float(), head.maps(obs["images"]["front"][None])[0].half().float())


def test_the_refinement_trains_the_localizer_and_nothing_else(poses_policy, frames_file, tmp_path):
    from intentionvla.infer.engine import InferenceEngine
    from intentionvla.model import load_policy
    from intentionvla.train.pose_head import LocalizerConfig, refine_localizer

    dataset, policy_dir = poses_policy[:2]
    out = tmp_path / "refined"
    cfg = LocalizerConfig(out=str(out), policy=str(policy_dir), dataset=str(dataset), frames=[str(frames_file[0])],
                          steps=3, batch_size=4, warmup_steps=0, progress=False)
    assert refine_localizer(cfg).step == 3
    before, after = load_policy(policy_dir), load_policy(out)
    changed = {k for k, v in after.policy.state_dict().items() if not torch.equal(v, before.policy.state_dict()[k])}
    assert changed and all(k.startswith("object_poses.localizer.") for k in changed)
    assert after.extra["stage"] == "localizer" and after.extra["init"] == str(policy_dir)
    assert after.extra["localizer"]["rollout_frames"] == frames_file[1]["frames"]
    assert after.extra["reasoning_objects"] == before.extra["reasoning_objects"]  # the grammar is kept
    assert (out / "feature_cache" / "pose-maps.safetensors").is_file()
    with pytest.raises(ValueError, match="--resume"):  # a finished run is neither redone nor replaced
        refine_localizer(cfg)
    assert refine_localizer(dataclasses.replace(cfg, resume=True)).step == 3

    from intentionvla.sim.env import IntentionSimEnv

    env = IntentionSimEnv(cameras=("front",), image_size=64)
    obs, info = env.reset(seed=4, options={"task": TASKS[0]})
    env.close()
    result = InferenceEngine.from_checkpoint(out).infer(obs["images"]["front"], info["instruction"], obs["state"],
                                                       seed=0)
    assert result.actions.shape == (16, 7) and np.isfinite(result.actions).all()


def test_a_per_object_readout_is_split_from_the_joint_one_and_saved(poses_policy, frames_file, tmp_path):
    """--readout per-object: the refined checkpoint loads with the per-object readout (its
    MLPs in place of the joint one), every weight outside the localizer is the input's, and
    a resumed finished run loads the split checkpoint without splitting it again."""
    from intentionvla.model import load_policy
    from intentionvla.train.pose_head import LocalizerConfig, refine_localizer

    dataset, policy_dir = poses_policy[:2]
    out = tmp_path / "per-object"
    cfg = LocalizerConfig(out=str(out), policy=str(policy_dir), dataset=str(dataset), frames=[str(frames_file[0])],
                          steps=2, batch_size=4, warmup_steps=0, progress=False, readout="per-object")
    assert refine_localizer(cfg).step == 2
    before, after = load_policy(policy_dir), load_policy(out)
    assert before.policy.config.pose.readout == "joint" and after.policy.config.pose.readout == "per-object"
    old, new = before.policy.state_dict(), after.policy.state_dict()
    assert any(k.startswith("object_poses.localizer.mlp.") for k in old)
    assert not any(k.startswith("object_poses.localizer.mlp.") for k in new)
    assert any(k.startswith("object_poses.localizer.object_mlps.1.") for k in new)
    assert all(torch.equal(v, old[k]) for k, v in new.items() if not k.startswith("object_poses.localizer."))
    assert refine_localizer(dataclasses.replace(cfg, resume=True)).step == 2


def test_bad_frames_and_settings_are_named(poses_policy, frames_file, tmp_path):
    from intentionvla.eval.pose_frames import collect_pose_frames
    from intentionvla.train.pose_head import LocalizerConfig, refine_localizer

    dataset, policy_dir = poses_policy[:2]

    def run(frames, **kw):
        return refine_localizer(LocalizerConfig(out=str(tmp_path / "o"), policy=str(policy_dir), dataset=str(dataset),
                                                frames=[str(frames)], steps=1, batch_size=2, progress=False, **kw))

    with pytest.raises(FileNotFoundError, match="collect-poses"):
        run(tmp_path / "missing.safetensors")
    with pytest.raises(ValueError, match="frames-share"):
        run(frames_file[0], frames_share=1.5)
    with pytest.raises(ValueError, match="--readout"):
        run(frames_file[0], readout="joint-ish")
    wrong = tmp_path / "other-objects.safetensors"
    with safe_open(str(frames_file[0]), framework="pt") as f:
        tensors, meta = {k: f.get_tensor(k) for k in f.keys()}, dict(f.metadata())
    summary = json.loads(meta["summary"])
    meta["summary"] = json.dumps({**summary, "objects": ["cup", "plate"]})
    save_file(tensors, str(wrong), metadata=meta)
    with pytest.raises(ValueError, match="cup"):
        run(wrong)
    shutil.rmtree(tmp_path / "o", ignore_errors=True)
    meta["summary"] = json.dumps({**summary, "stand_ins": {"real hand": "hand"}})
    save_file(tensors, str(wrong), metadata=meta)
    with pytest.raises(ValueError, match="not training data"):  # diagnosis frames
        run(wrong)
    shutil.rmtree(tmp_path / "o", ignore_errors=True)
    moved = tmp_path / "other-camera.safetensors"
    calibration = json.loads(meta["calibration"])
    meta = {"summary": json.dumps(summary), "calibration": json.dumps({**calibration, "t": [9.0, 9.0, 9.0]})}
    save_file(tensors, str(moved), metadata=meta)
    with pytest.raises(ValueError, match="another camera"):
        run(moved)
    with pytest.raises(ValueError, match="--every"):
        collect_pose_frames(policy_dir, ["id-direct"], 1, 1, 0, tmp_path / "x.safetensors", progress=False)


@pytest.fixture(scope="module")
def grounding_file(poses_policy, tmp_path_factory):
    from intentionvla.eval.pose_frames import collect_grounding_frames

    out = tmp_path_factory.mktemp("grounding") / "grounding.safetensors"
    return out, collect_grounding_frames(poses_policy[1], 2, 7, 40, out, progress=False)


def test_grounding_frames_are_labelled_by_kind_with_each_scenes_instruction(grounding_file):
    from intentionvla.data.pose_frames import read_pose_frames
    from intentionvla.sim.objects import kind_name, load_catalog

    path, summary = grounding_file
    catalog = load_catalog()
    tensors, stored, _ = read_pose_frames(path)
    assert stored == summary and summary["rollouts"] == 2 and len(summary["episodes"]) == 2
    assert summary["frames"] == tensors["maps"].shape[0] >= 2  # each scene's reset at least
    assert summary["catalog"]["plate_white"] == {"kind": "plate", "description": "white plate"}
    for scene in summary["episodes"]:
        target, placement = scene["looks"]
        assert scene["objects"] == [kind_name(target), kind_name(placement)]
        assert catalog[placement].grounding and placement != scene["objects"][1]  # a grounding look of its kind
        assert scene["instructions"][0].startswith("Put the ") and len(scene["instructions"]) == 2
        description = catalog[placement].description  # the intention says where it goes
        assert " It goes " in scene["instructions"][1] and scene["instructions"][1].endswith(f" the {description}.")
        assert scene["scene"][:2] == scene["looks"] and scene["frames"] >= 1
    assert sum(s["frames"] for s in summary["episodes"]) == summary["frames"]
    kinds = [[summary["objects"][i] for i in row] for row in tensors["objects"].tolist()]
    assert kinds[0] == summary["episodes"][0]["objects"]


def _acts_named_by_the_text_namer(checkpoint) -> None:
    """The engine of a text-named checkpoint acts on a reset frame, and names by the namer."""
    from intentionvla.infer.engine import InferenceEngine
    from intentionvla.sim.env import IntentionSimEnv

    env = IntentionSimEnv(cameras=("front",), image_size=64)
    obs, info = env.reset(seed=4, options={"task": TASKS[0]})
    env.close()
    engine = InferenceEngine.from_checkpoint(checkpoint)
    result = engine.infer(obs["images"]["front"], info["instruction"], obs["state"], seed=0)
    assert result.actions.shape == (16, 7) and np.isfinite(result.actions).all()
    assert info["instruction"] in engine.policy.object_poses.namer._embedded  # named by the text namer


def test_a_text_namer_is_fitted_with_the_grounding_kinds_and_the_engine_names_by_it(poses_policy, grounding_file,
                                                                                   tmp_path):
    """--add-objects --namer text: the head learns the scenes' kinds (appended to its own),
    a text namer over them names the training instructions, every other weight outside the
    localizer and the namer is the input's, and the engine acts through the namer."""
    from intentionvla.model import load_policy
    from intentionvla.sim.tasks import get_task
    from intentionvla.train.pose_head import LocalizerConfig, refine_localizer

    from tiny_fixtures import build_tiny_sentence_encoder

    dataset, policy_dir = poses_policy[:2]
    texts = [get_task(t).direct for t in TASKS] + [i for s in grounding_file[1]["episodes"] for i in s["instructions"]]
    encoder = build_tiny_sentence_encoder(tmp_path / "encoder", texts)
    cfg = LocalizerConfig(out=str(tmp_path / "named"), policy=str(policy_dir), dataset=str(dataset),
                          frames=[str(grounding_file[0])], steps=2, batch_size=4, warmup_steps=0, progress=False,
                          add_objects=True, namer="text", text_encoder=str(encoder))
    with pytest.raises(ValueError, match="--add-objects"):  # kinds the head lacks, not added
        refine_localizer(dataclasses.replace(cfg, add_objects=False, out=str(tmp_path / "refused")))
    assert refine_localizer(cfg).step == 2
    before, after = load_policy(policy_dir), load_policy(tmp_path / "named")
    head = after.policy.object_poses
    assert after.policy.config.pose.namer == "text" and head.namer is not None
    assert head.objects[:len(before.policy.object_poses.objects)] == before.policy.object_poses.objects
    assert set(grounding_file[1]["objects"]) <= set(head.objects)
    report = after.extra["localizer"]["namer"]
    assert report["examples"] == len(TASKS) + 2 * 2 and 0.0 <= report["train_accuracy"] <= 1.0
    old = before.policy.state_dict()
    kept = [k for k in old if not k.startswith(("object_poses.localizer.", "object_poses.classifier."))]
    assert all(torch.equal(after.policy.state_dict()[k], old[k]) for k in kept)

    _acts_named_by_the_text_namer(tmp_path / "named")


def test_stage2_fits_a_text_namer_over_the_datasets_objects_and_trains_its_presence_head(poses_policy, tmp_path):
    """`train stage2 --namer text`: no grounding frames; the namer's kinds are the dataset's
    own objects, it and its presence head are fitted once before the loop (a resumed run
    keeps them), and the engine names by the namer."""
    from intentionvla.model import load_policy
    from intentionvla.sim.tasks import get_task
    from intentionvla.train.stage2 import Stage2Config, run_stage2

    from tiny_fixtures import build_tiny_sentence_encoder

    dataset, _, ladder = poses_policy[:3]
    encoder = build_tiny_sentence_encoder(tmp_path / "encoder", [get_task(t).direct for t in TASKS])
    cfg = Stage2Config(out=str(tmp_path / "named"), dataset=str(dataset), init=str(ladder / "full-stage1"), steps=2,
                       batch_size=4, warmup_steps=0, progress=False, namer="text", text_encoder=str(encoder))
    with pytest.raises(ValueError, match="--namer"):
        run_stage2(dataclasses.replace(cfg, namer="vlm", out=str(tmp_path / "refused")))
    run_stage2(dataclasses.replace(cfg, stop_after=1, save_every=1))
    halfway = load_policy(tmp_path / "named")
    assert run_stage2(dataclasses.replace(cfg, resume=True)).step == 2
    after = load_policy(tmp_path / "named")
    head, init = after.policy.object_poses, load_policy(ladder / "full-stage1").policy.object_poses
    assert after.policy.config.pose.namer == "text" and head.namer is not None
    assert head.objects == init.objects  # the dataset's objects only: no kinds added
    assert after.extra["namer"]["examples"] == len(TASKS) and after.extra["namer"] == halfway.extra["namer"]
    assert set(after.extra["namer"]["looks"]) <= set(head.objects)
    assert after.extra["namer"]["presence_accuracy"] >= 0.9  # its own frames' scenes, told apart
    state, half = after.policy.state_dict(), halfway.policy.state_dict()
    fitted = [k for k in state if k.startswith(("object_poses.namer.", "object_poses.presence."))]
    assert fitted and all(torch.equal(state[k], half[k]) for k in fitted)  # fitted once, before the loop
    assert not all(torch.equal(state[k], half[k]) for k in state if k.startswith("object_poses.localizer."))

    _acts_named_by_the_text_namer(tmp_path / "named")


def test_the_ladder_refines_then_teaches_kinds_and_evaluates_that_policy(poses_policy, grounding_file, tmp_path):
    """--refine-readout per-object --ground-scenes N: the refinement (its readout split) goes to
    full-refined, the grounding scenes' kinds and a text namer are added on top of it into
    full, and full is what the ladder evaluates; the rollout frames already collected are reused."""
    from intentionvla.ladder.run import LadderConfig, run_ladder
    from intentionvla.model import load_policy
    from intentionvla.sim.tasks import get_task

    from tiny_fixtures import build_tiny_sentence_encoder

    dataset, _, ladder = poses_policy[:3]
    copy = tmp_path / "ladder"
    shutil.copytree(ladder, copy, ignore=shutil.ignore_patterns("full", "full-eval*", "ladder*.json"))
    rollouts = (copy / "full-rollout-poses.safetensors").stat().st_mtime_ns
    texts = [get_task(t).direct for t in TASKS] + [i for s in grounding_file[1]["episodes"] for i in s["instructions"]]
    encoder = build_tiny_sentence_encoder(tmp_path / "encoder", texts)
    recipe = dataclasses.replace(REFINED_TINY, refine_readout="per-object", ground_scenes=1, text_encoder=str(encoder))
    cfg = LadderConfig(out=str(copy), dataset=str(dataset), rungs=["full"], config="tiny", recipe=recipe, trials=1,
                       suites=["hri-static"], workers=1, progress=False, max_steps=8)
    report = run_ladder(cfg)
    refined, grounded = load_policy(copy / "full-refined"), load_policy(copy / "full")
    assert refined.policy.config.pose.readout == "per-object" and refined.policy.object_poses.namer is None
    assert grounded.extra["init"] == str(copy / "full-refined") and grounded.policy.config.pose.namer == "text"
    assert set(grounded.policy.object_poses.objects) > set(refined.policy.object_poses.objects)
    assert grounded.extra["localizer"]["train"]["frames"][0].endswith("full-rollout-poses.safetensors")
    assert (copy / "full-rollout-poses.safetensors").stat().st_mtime_ns == rollouts  # not collected again
    times = json.loads((copy / "full-train.json").read_text())
    assert {"collect_grounding_s", "grounding_s"} <= set(times)
    assert report["rungs"]["full"]["trials"] == 1
    with pytest.raises(ValueError, match="--refine-localizer"):
        LadderConfig(out=str(copy), rungs=["full"], recipe=dataclasses.replace(REFINED_TINY, refine_localizer=False,
                                                                                 ground_scenes=1)).validate()


def test_scene_labels_mark_the_kinds_a_frame_holds_and_unknown_scenes():
    """A grounding file's per-scene objects become per-frame kind labels (a white plate and a
    grey mat are a plate and a mat); a file without scenes gives unknown rows."""
    from intentionvla.train.pose_head import frame_scenes, scene_labels

    summary = {"episodes": [{"scene": ["rag", "plate_white", "mat_grey"], "frames": 2},
                            {"scene": ["phone", "hand"], "frames": 1}]}
    scenes = frame_scenes(summary, 3)
    assert scenes == [["rag", "plate_white", "mat_grey"]] * 2 + [["phone", "hand"]]
    assert frame_scenes(summary, 4) == [[]] * 4 and frame_scenes({}, 2) == [[], []]  # counts disagree: unknown
    table = {n: {"kind": k, "description": n} for n, k in (("rag", "rag"), ("plate white", "plate"),
                                                           ("mat grey", "mat"), ("phone", "phone"), ("hand", "hand"))}
    labels = scene_labels(scenes + [[]], ("hand", "rag", "plate", "mat", "phone"), table)
    assert labels["scene"].tolist() == [[0, 1, 1, 1, 0]] * 2 + [[1, 0, 0, 0, 1], [0, 0, 0, 0, 0]]
    assert labels["scene_known"].tolist() == [True, True, True, False]
    with pytest.raises(ValueError, match="collect-grounding"):  # an object the frames' catalog lacks
        scene_labels([["teapot"]], ("hand",), table)
