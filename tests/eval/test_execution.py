"""Action execution: steps per chunk, ACT-style temporal ensembling, settling before a gripper change."""
from __future__ import annotations

import numpy as np
import pytest

from intentionvla.eval.execution import ActionScheduler


def _chunk(start: int, horizon: int) -> np.ndarray:
    """Chunk whose action for absolute step t is t (all 7 dims): easy to read back. (H, 7)"""
    return np.repeat(np.arange(start, start + horizon, dtype=np.float32)[:, None], 7, axis=1)


def _run(scheduler: ActionScheduler, steps: int, horizon: int, offset=lambda q: 0.0) -> tuple[list[int], list[float]]:
    queries, executed = [], []
    for t in range(steps):
        if scheduler.needs_query(t):
            scheduler.add_reply(t, {"actions": _chunk(t, horizon) + offset(len(queries))})
            queries.append(t)
        executed.append(float(scheduler.action(t)[0]))
    return queries, executed


def test_whole_chunk_is_executed_before_requery() -> None:
    queries, executed = _run(ActionScheduler(None), steps=10, horizon=4)
    assert queries == [0, 4, 8]
    assert executed == list(range(10))


def test_steps_per_chunk_requeries_early_and_short_chunks_requery() -> None:
    assert _run(ActionScheduler(3), steps=9, horizon=8)[0] == [0, 3, 6]
    assert _run(ActionScheduler(5), steps=6, horizon=2)[0] == [0, 2, 4]  # chunk of 2 < 5 steps


def test_temporal_ensemble_weights_oldest_highest() -> None:
    decay = 0.5
    # The q-th chunk predicts t + 10*q for step t, so the ensemble's mix is visible.
    queries, executed = _run(ActionScheduler(None, True, decay), steps=3, horizon=4, offset=lambda q: 10.0 * q)
    assert queries == [0, 1, 2]  # ensembling queries every step by default
    w = np.exp(-decay * np.arange(3))
    assert executed[0] == 0.0
    assert executed[1] == pytest.approx(1 + (w[:2] * [0, 10]).sum() / w[:2].sum())
    assert executed[2] == pytest.approx(2 + (w * [0, 10, 20]).sum() / w.sum())


def test_bad_settings_and_shapes_raise() -> None:
    with pytest.raises(ValueError, match="steps_per_chunk"):
        ActionScheduler(0)
    with pytest.raises(ValueError, match=r"expected \(H, 7\)"):
        ActionScheduler().add_reply(0, {"actions": np.zeros((4, 6))})


def _grasp_reply() -> dict:
    """Four steps down to z = 0 with position targets; the gripper closes at step 2. (4, 7), (4, 3)"""
    actions = np.zeros((4, 7), np.float32)
    actions[:, 6] = [1, 1, 0, 0]
    return {"actions": actions, "targets": np.array([[0, 0, 0.02], [0, 0, 0.01], [0, 0, 0], [0, 0, 0]], np.float32)}


def test_a_chunk_with_targets_closes_the_gripper_on_schedule() -> None:
    heights = [0.03, 0.02, 0.01, 0.006]  # measured z: the arm lags its targets
    plain = ActionScheduler(4)
    plain.add_reply(0, _grasp_reply())
    executed = [plain.action(t, np.array([0, 0, z], np.float32)) for t, z in enumerate(heights)]
    assert [a[6] for a in executed] == [1, 1, 0, 0]
    assert [round(float(a[2]), 3) for a in executed] == [-0.01, -0.01, -0.01, -0.006]  # target - measured


def test_eval_decodes_under_the_vocabulary_the_server_does(tmp_path):
    """The checkpoint's object vocabulary is what eval and the server both decode under
    (eval once widened it to the simulator's catalog, so its numbers were not the server's)."""
    from intentionvla.core.grammar import paired_phrases
    from intentionvla.infer.policy import CheckpointPolicy
    from intentionvla.infer import InferenceEngine
    from intentionvla.model import build_tiny_policy, default_action_stats, save_policy

    policy = build_tiny_policy("intentionvla", ["move left to phone", "stay at hand"], vocab_size=300)
    save_policy(policy, tmp_path / "ck", default_action_stats(), {"reasoning_objects": ["phone", "hand"],
                                                                   "reasoning_grammar": "paired"})
    evaluated = CheckpointPolicy.from_checkpoint(tmp_path / "ck")
    served = InferenceEngine.from_checkpoint(tmp_path / "ck")  # what `intentionvla serve` loads
    assert evaluated.engine.constrained and served.constrained
    assert evaluated.engine.constraint.trie == served.constraint.trie
    assert evaluated.engine.constraint.num_phrases == len(paired_phrases(["phone", "hand"]))
    assert evaluated.camera == policy.config.camera == "front"  # the checkpoint's camera
