"""The report builder on fixed results files: tables, CSV, chart, missing data."""
from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest
from PIL import Image

from intentionvla.cli import main
from intentionvla.eval.report import build_report, collect_models


def _suite(rates: dict[str, float], trials: int = 10, inference_s: float = 0.5) -> dict:
    tasks = {t: {"success_rate": r, "trials": trials} for t, r in rates.items()}
    return {"success_rate": sum(rates.values()) / len(rates), "trials": trials * len(rates),
            "mean_inference_s": inference_s, "tasks": tasks}


def _write(path: Path, suites: dict, **config) -> Path:
    path.write_text(json.dumps({"suites": suites, "config": config}))
    return path


@pytest.fixture()
def results_files(tmp_path: Path) -> list[Path]:
    ours = _write(
        tmp_path / "ours.json",
        {
            "id-direct": _suite({"phone_on_hand": 0.6, "rag_on_hand": 0.4}),
            "id-intention": _suite({"phone_on_hand": 0.7, "rag_on_hand": 0.3}),
            "unseen-instruction": _suite({"phone_on_hand": 0.3, "rag_on_hand": 0.2}),
            "novel-object": _suite({"marker_in_pencil_box": 0.2}),
            "hri-static": _suite({"phone_on_hand_static": 0.4}, inference_s=0.72),
            "hri-moving": _suite({"phone_on_hand_moving": 0.3}, inference_s=0.70),
        },
        label="IntentionVLA", ablation=["full", "expert-only"], seed=0,
    )
    ecot = _write(  # only two suites: everything else must show as "-"
        tmp_path / "ecot.json",
        {"id-direct": _suite({"phone_on_hand": 0.2, "rag_on_hand": 0.3}),
         "unseen-instruction": _suite({"phone_on_hand": 0.1, "rag_on_hand": 0.2})},
        policy_type="ecot",
    )
    no_intent = _write(
        tmp_path / "no_intention.json",
        {"id-intention": _suite({"phone_on_hand": 0.3, "rag_on_hand": 0.4})},
        label="w/o intention", ablation="no-intention",
    )
    return [ours, ecot, no_intent]


def _csv(path: Path) -> list[list[str]]:
    with path.open() as f:
        return list(csv.reader(f))


def test_tables_markdown_csv_and_chart(results_files: list[Path], tmp_path: Path) -> None:
    out = tmp_path / "report"
    markdown = build_report(results_files, out)

    # Table I: rows = tasks + average; direct and intention columns per model.
    table1 = _csv(out / "table1_in_distribution.csv")
    assert table1[0] == ["Task", "Direct: IntentionVLA", "Direct: ecot", "Direct: w/o intention",
                         "Intention: IntentionVLA", "Intention: ecot", "Intention: w/o intention"]
    assert table1[1] == ["Phone on hand", "60.0", "20.0", "", "70.0", "", "30.0"]
    assert table1[-1] == ["Average success rate", "50.0", "25.0", "", "50.0", "", "35.0"]
    assert ("| Phone on hand | **60.0 [31.3-83.2] (10)** | 20.0 [5.7-51.0] (10) | - | **70.0 [39.7-89.2] (10)** "
            "| - | 30.0 [10.8-60.3] (10) |") in markdown

    # Dev and test side by side: no test results yet, so every test column is "-".
    splits = _csv(out / "dev_and_test.csv")
    assert splits[0][:2] == ["Suite", "Dev: IntentionVLA"] and splits[0][4] == "Test: IntentionVLA"
    assert splits[1] == ["id-direct", "50.0", "25.0", "", "", "", ""]

    # Unseen instructions: the chart exists and is a real PNG; its data table too.
    with Image.open(out / "unseen_instruction.png") as img:
        img.verify()
        assert img.format == "PNG"
    assert _csv(out / "unseen_instruction.csv")[-1] == ["Average success rate", "25.0", "15.0", ""]
    assert "![Unseen instructions](unseen_instruction.png)" in markdown

    # Novel objects: rows = models, columns = tasks + average; ecot never ran it.
    novel = _csv(out / "novel_object.csv")
    assert novel[0] == ["Model", "Marker in pencil box", "Average"]
    assert novel[1:] == [["IntentionVLA", "20.0", "20.0"], ["ecot", "", ""], ["w/o intention", "", ""]]

    # HRI: both suites plus the mean inference time (weighted by trials here).
    hri = _csv(out / "hri.csv")
    assert hri[1][:3] == ["IntentionVLA", "40.0", "30.0"]
    assert float(hri[1][3]) == pytest.approx(0.71)
    assert hri[2] == ["ecot", "", "", ""]

    # Ablations come from config.ablation, evaluated on id-intention.
    pre = _csv(out / "ablation_pretraining.csv")
    assert pre[0] == ["Task", "Full data", "w/o intention reason", "w/o spatial reason", "w/o compact reasoning"]
    assert pre[1] == ["Phone on hand", "70.0", "30.0", "", ""]
    fine = _csv(out / "ablation_finetuning.csv")
    assert fine[-1] == ["Average success rate", "", "50.0"]

    assert (out / "report.md").read_text() == markdown
    assert "Success rate (%) [95% Wilson interval] (trials) over 10 trials per task." in markdown
    assert "from `" in markdown and "ours.json" in markdown  # provenance section


def test_missing_suites_do_not_crash_and_no_chart_without_data(tmp_path: Path) -> None:
    only_direct = _write(tmp_path / "a.json", {"id-direct": _suite({"phone_on_hand": 1.0}, trials=2)}, label="A")
    markdown = build_report([only_direct], tmp_path / "out")
    assert not (tmp_path / "out" / "unseen_instruction.png").exists()
    assert "No results for suite(s) unseen-instruction." in markdown
    assert _csv(tmp_path / "out" / "hri.csv")[1] == ["A", "", "", ""]
    assert "| Average success rate | 100.0 [34.2-100.0] (2) | - |" in markdown  # no bold with a single value


def test_same_label_files_merge(tmp_path: Path) -> None:
    a = _write(tmp_path / "a.json", {"id-direct": _suite({"t1": 0.5})}, label="M")
    b = _write(tmp_path / "b.json", {"id-intention": _suite({"t1": 0.25})}, label="M", ablation=["full"])
    (model,) = collect_models([a, b])
    assert model.rate("id-direct", "t1") == 50.0 and model.rate("id-intention") == 25.0
    assert model.ablation == ["full"] and len(model.sources) == 2


def test_uneven_trials_are_reported_per_model(tmp_path: Path) -> None:
    a = _write(tmp_path / "a.json", {"id-direct": _suite({"t1": 0.5}, trials=10)}, label="A")
    b = _write(tmp_path / "b.json", {"id-direct": _suite({"t1": 0.5}, trials=50)}, label="B")
    assert "trials per task: A 10, B 50" in build_report([a, b], tmp_path / "out")


@pytest.mark.parametrize(
    ("content", "message"),
    [("{not json", "not valid JSON"), ('{"config": {}}', "no 'suites'"),
     ('{"suites": {"id-direct": {"trials": 1, "tasks": {}}}}', "lacks 'success_rate'"),
     ('{"suites": {}, "config": {"ablation": ["bogus"]}}', "unknown ablation tag")],
)
def test_bad_results_files_give_clear_errors(tmp_path: Path, content: str, message: str) -> None:
    bad = tmp_path / "bad.json"
    bad.write_text(content)
    with pytest.raises(ValueError, match=message):
        build_report([bad], tmp_path / "out")


def test_report_cli(results_files: list[Path], tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    out = tmp_path / "cli_report"
    assert main(["report", *map(str, results_files), "--out", str(out)]) == 0
    assert "Table I" in capsys.readouterr().out
    assert (out / "report.md").is_file() and (out / "hri.csv").is_file()
    assert main(["report", str(tmp_path / "missing.json"), "--out", str(out)]) == 2
    assert "results file not found" in capsys.readouterr().err


def _trial(suite: str, task: str, success: bool, grasped: bool | None, closest: float = 0.1,
           placed: bool | None = None) -> dict:
    rec = {"suite": suite, "task": task, "success": success, "mean_inference_s": 0.1, "inference_calls": 2}
    if grasped is not None:
        rec |= {"grasped": grasped, "min_target_distance_m": closest}
    return rec if placed is None else rec | {"placed": placed}


def test_progress_table_from_trial_records(tmp_path: Path) -> None:
    from intentionvla.eval.results import summarize_trials

    records = [_trial("id-direct", "t1", False, True, 0.02, placed=True),
               _trial("id-direct", "t1", False, False, 0.30, placed=False),
               _trial("id-direct", "t2", True, True, 0.01, placed=True),
               _trial("hri-static", "t3", False, False, 0.2, placed=False)]
    new = summarize_trials(records)
    assert new["id-direct"]["grasp_rate"] == pytest.approx(2 / 3)
    assert new["id-direct"]["placed_rate"] == pytest.approx(2 / 3)
    assert new["id-direct"]["closest_approach_m"] == pytest.approx(0.02)  # median of 0.02, 0.30, 0.01
    assert new["id-direct"]["tasks"]["t1"] == {"success_rate": 0.0, "grasp_rate": 0.5, "placed_rate": 0.5,
                                               "closest_approach_m": pytest.approx(0.16), "trials": 2,
                                               "successes": 0, "interval95": [0.0, pytest.approx(0.6576, abs=1e-4)]}
    old = summarize_trials([_trial("id-direct", "t1", True, None)])  # written before progress tracking
    assert not {"grasp_rate", "placed_rate", "closest_approach_m"} & set(old["id-direct"])
    # records from before the placed flag keep their grasp rate and get no placed rate
    mixed = summarize_trials([_trial("id-direct", "t1", True, True), _trial("id-direct", "t1", False, True, placed=False)])
    assert mixed["id-direct"]["grasp_rate"] == 1.0 and "placed_rate" not in mixed["id-direct"]

    # A file whose summaries predate the metrics gets them from its trial records.
    a = tmp_path / "a.json"
    a.write_text(json.dumps({"suites": summarize_trials([_trial("id-direct", "t1", False, None)]),
                             "trials": records, "config": {"label": "A"}}))
    b = _write(tmp_path / "b.json", old, label="B")
    markdown = build_report([a, b], tmp_path / "out")
    progress = _csv(tmp_path / "out" / "progress.csv")
    assert progress[0] == ["Suite", "Grasp %: A", "Grasp %: B", "Placed %: A", "Placed %: B",
                           "Closest cm: A", "Closest cm: B"]
    assert progress[1][0] == "id-direct" and progress[2][0] == "hri-static"
    assert [float(progress[1][c]) for c in (1, 3, 5)] == pytest.approx([66.667, 66.667, 2.0], abs=1e-3)
    assert [float(progress[2][c]) for c in (1, 3, 5)] == pytest.approx([0.0, 0.0, 20.0], abs=1e-3)
    assert progress[1][2] == progress[1][4] == progress[1][6] == ""  # B predates the metrics
    assert "Partial progress: grasp rate, placed rate and closest approach" in markdown

    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"suites": {}, "trials": [{"suite": "id-direct"}]}))
    with pytest.raises(ValueError, match="malformed trial records"):
        build_report([bad], tmp_path / "out")
