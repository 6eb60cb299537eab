"""A checkpoint says how many actions of each chunk to execute (config.json
extra.execution, which stage 2 records): eval executes that many unless told otherwise and
says in its results which it used; a checkpoint without it is executed a whole chunk at a time."""
from __future__ import annotations

import json
from pathlib import Path

import pytest

from intentionvla.cli import main
from intentionvla.eval.policy import checkpoint_steps_per_chunk, steps_per_chunk_for
from intentionvla.eval.runner import evaluate


def _eval(policy: Path, out: Path, *extra: str) -> dict:
    assert main(["eval", "--policy", str(policy), "--suite", "hri-static", "--trials", "1", "--max-steps", "6",
                 "--no-progress", "--json", str(out), *extra]) == 0
    return json.loads(out.read_text())


def test_eval_executes_the_checkpoints_steps_per_chunk_unless_told(executing_checkpoint: Path, tmp_path: Path,
                                                                   capsys: pytest.CaptureFixture) -> None:
    assert checkpoint_steps_per_chunk(executing_checkpoint) == 2  # of its 4-step chunks
    recommended = _eval(executing_checkpoint, tmp_path / "recommended.json")
    config = recommended["config"]
    assert (config["steps_per_chunk"], config["steps_per_chunk_from"]) == (2, "checkpoint")
    assert recommended["trials"][0]["inference_calls"] == 3  # steps 0, 2, 4 of 6
    assert "steps per chunk: 2 (checkpoint)" in capsys.readouterr().out

    told = _eval(executing_checkpoint, tmp_path / "told.json", "--steps-per-chunk", "3")
    assert (told["config"]["steps_per_chunk"], told["config"]["steps_per_chunk_from"]) == (3, "given")
    assert told["trials"][0]["inference_calls"] == 2  # steps 0 and 3

    ensembled = _eval(executing_checkpoint, tmp_path / "ensembled.json", "--temporal-ensemble")
    assert (ensembled["config"]["steps_per_chunk"], ensembled["config"]["steps_per_chunk_from"]) == (None, "default")
    assert ensembled["trials"][0]["inference_calls"] == 6  # ensembling still asks every step


def test_a_checkpoint_without_it_executes_the_whole_chunk(tiny_checkpoint: Path) -> None:
    assert checkpoint_steps_per_chunk(tiny_checkpoint) is None
    res = evaluate(str(tiny_checkpoint), "hri-static", trials=1, max_steps=6, progress=False)
    assert (res["config"]["steps_per_chunk"], res["config"]["steps_per_chunk_from"]) == (None, "default")
    assert res["trials"][0]["inference_calls"] == 2  # steps 0 and 4: 4-step chunks


def test_where_the_steps_per_chunk_come_from(tmp_path: Path) -> None:
    assert steps_per_chunk_for("ws://host:1", None, served={"steps_per_chunk": 8}) == (8, "server")
    assert steps_per_chunk_for("ws://host:1", None, served={}) == (None, "default")  # a server that does not say
    assert steps_per_chunk_for("ws://host:1", 4, served={"steps_per_chunk": 8}) == (4, "given")
    assert steps_per_chunk_for("expert", None) == (None, "default")
    with pytest.raises(ValueError, match="the policy server's metadata: steps_per_chunk must be an integer >= 1"):
        steps_per_chunk_for("ws://host:1", None, served={"steps_per_chunk": "8"})
    (tmp_path / "config.json").write_text(json.dumps({"extra": {"execution": {"steps_per_chunk": 0}}}))
    with pytest.raises(ValueError, match=r"config.json extra.execution: steps_per_chunk must be an integer >= 1"):
        checkpoint_steps_per_chunk(tmp_path)
