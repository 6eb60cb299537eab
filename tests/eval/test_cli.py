"""`intentionvla eval` end to end, including instruction files good and bad."""
from __future__ import annotations

import json
import shlex
from pathlib import Path

import pytest

from intentionvla.cli import main


def _eval(tmp_path: Path, *extra: str) -> list[str]:
    return ["eval", "--policy", "expert", "--suite", "hri-static", "--trials", "2", "--max-steps", "2",
            "--no-progress", "--json", str(tmp_path / "results.json"), *extra]


def test_eval_with_instruction_file_writes_results(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    instructions = tmp_path / "instructions.yaml"
    instructions.write_text("phone_on_real_hand:\n  - I need to ring my dentist.\n  - Where is my mobile?\n")
    assert main(_eval(tmp_path, "--instructions", str(instructions), "--label", "Expert",
                      "--ablation", "full")) == 0
    out = capsys.readouterr().out
    assert "hri-static: success" in out and "wrote" in out
    results = json.loads((tmp_path / "results.json").read_text())
    assert [t["instruction"] for t in results["trials"]] == ["I need to ring my dentist.", "Where is my mobile?"]
    config = results["config"]
    assert config["label"] == "Expert" and config["ablation"] == ["full"]
    assert config["instructions"] == str(instructions)
    assert config["command"].startswith("intentionvla eval --policy expert --suite hri-static --trials 2")
    # the whole resolved config is saved, and the recorded command is derived from it
    from intentionvla.core.run_config import parse
    from intentionvla.eval.config import EvalConfig

    run = EvalConfig(**config["run"])
    assert (run.max_steps, run.progress, run.label) == (2, False, "Expert")
    assert parse(EvalConfig, shlex.split(config["command"])[2:], "intentionvla eval") == run
    assert not (tmp_path / "results.json.partial.jsonl").exists()  # the resume log is removed when done


@pytest.mark.parametrize(
    ("name", "content", "message"),
    [
        ("missing.yaml", None, "instruction file not found"),
        ("broken.yaml", "phone_on_real_hand: [unclosed\n", "is not valid"),
        ("list.json", '["not", "a", "mapping"]', "must map task ids"),
        ("unknown.yaml", "no_such_task:\n  - hi\n", "unknown task 'no_such_task'"),
        ("empty_list.yaml", "phone_on_real_hand: []\n", "non-empty list"),
        ("other_suite.yaml", "phone_on_hand:\n  - give me the phone\n", "in none of the suites"),
    ],
)
def test_bad_instruction_files_fail_clearly(tmp_path: Path, capsys: pytest.CaptureFixture,
                                             name: str, content: str | None, message: str) -> None:
    path = tmp_path / name
    if content is not None:
        path.write_text(content)
    assert main(_eval(tmp_path, "--instructions", str(path))) == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "results.json").exists()


def test_unknown_suite_fails_clearly(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    args = _eval(tmp_path)
    args[args.index("hri-static")] = "hri-static,id-bogus"
    assert main(args) == 2
    err = capsys.readouterr().err
    assert "unknown suite(s) ['id-bogus']" in err and "id-direct" in err
