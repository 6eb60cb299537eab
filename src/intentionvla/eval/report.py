"""Results files -> the paper's tables (Markdown + CSV) and the unseen-instruction chart.

Each results file describes one model (or one ablation variant). Its column/row name is
`config.label` (set by `intentionvla eval --label`; falls back to `config.policy_type`,
then to the file name). Files with the same label are merged (e.g. one file per suite).
A file enters the ablation tables through `config.ablation`, a list of tags:
`full`, `no-intention`, `no-spatial`, `no-compact` (pretraining data) and
`vlm-and-expert`, `expert-only` (fine-tuning). Ablations are reported on the
`id-intention` suite, as in the paper. Anything missing is shown as "-".
"""
from __future__ import annotations

import csv
import io
import os
import sys
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from intentionvla.core.atomic import atomic_path
from intentionvla.eval.results import (
    EVAL_SUITES,
    FINETUNE_ABLATIONS,
    PRETRAIN_ABLATIONS,
    TEST_SUFFIX,
    load_results,
    parse_ablation_tags,
    summarize_trials,
    wilson_interval,
)

ID_DIRECT, ID_INTENTION = "id-direct", "id-intention"
UNSEEN, NOVEL = "unseen-instruction", "novel-object"
HRI_STATIC, HRI_MOVING = "hri-static", "hri-moving"
ABLATION_SUITE = ID_INTENTION
MISSING = "-"



class Rate(float):
    """A success rate in percent that carries its 95% interval (percent) and trial count;
    Markdown shows `66.7 [46.7-82.0] (24)`, CSV the rate alone."""

    low: float
    high: float
    trials: int

    def __new__(cls, percent: float, low: float, high: float, trials: int) -> Rate:
        rate = super().__new__(cls, percent)
        rate.low, rate.high, rate.trials = low, high, trials
        return rate


Cell = float | str | None  # float: a number to format (a Rate: with its interval); str: a row name; None: missing


@dataclass
class Model:
    """All results carrying one label, merged."""

    label: str
    ablation: list[str] = field(default_factory=list)
    suites: dict[str, dict[str, Any]] = field(default_factory=dict)
    sources: list[tuple[str, dict[str, Any]]] = field(default_factory=list)

    def value(self, suite: str, key: str, task: str | None = None) -> float | None:
        """The suite's (or task's) `key`, or None when it was not evaluated or its file
        lacks the key."""
        entry = self.suites.get(suite)
        if entry is not None and task is not None:
            entry = entry["tasks"].get(task)
        return None if entry is None or key not in entry else float(entry[key])

    def rate(self, suite: str, task: str | None = None, metric: str = "success_rate") -> float | None:
        """`metric` (success_rate, grasp_rate or placed_rate) in percent, or None (see `value`);
        a success rate is a Rate with its interval and trial count."""
        value = self.value(suite, metric, task)
        if value is None:
            return None
        entry = self.suites[suite] if task is None else self.suites[suite]["tasks"][task]
        if metric == "success_rate" and "trials" in entry:
            trials = int(entry["trials"])
            low, high = wilson_interval(round(value * trials), trials)
            return Rate(100.0 * value, 100.0 * low, 100.0 * high, trials)
        return 100.0 * value


@dataclass
class Table:
    name: str  # file stem of the CSV
    title: str
    header: list[str]
    rows: list[list[Cell]]
    formats: dict[int, str] = field(default_factory=dict)  # column -> format spec
    bold_in_row: list[list[int]] = field(default_factory=list)  # column groups
    bold_in_column: list[int] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)

    def _text(self, col: int, value: Cell) -> str:
        if value is None:
            return MISSING
        if isinstance(value, str):
            return value
        text = format(value, self.formats.get(col, ".1f"))
        if isinstance(value, Rate):
            text += f" [{value.low:.1f}-{value.high:.1f}] ({value.trials})"
        return text

    def _bold_cells(self) -> set[tuple[int, int]]:
        groups = [[(r, c) for c in cols] for r in range(len(self.rows)) for cols in self.bold_in_row]
        groups += [[(r, c) for r in range(len(self.rows))] for c in self.bold_in_column]
        bold: set[tuple[int, int]] = set()
        for cells in groups:
            values = [(self.rows[r][c], (r, c)) for r, c in cells]
            numbers = [v for v, _ in values if isinstance(v, float)]
            if len(numbers) > 1 and max(numbers) > min(numbers):
                bold.update(rc for v, rc in values if v == max(numbers))
        return bold

    def markdown(self) -> str:
        bold = self._bold_cells()
        lines = [f"### {self.title}", "", "| " + " | ".join(self.header) + " |"]
        lines.append("|" + "|".join([":---"] + ["---:"] * (len(self.header) - 1)) + "|")
        for r, row in enumerate(self.rows):
            cells = [self._text(c, v) for c, v in enumerate(row)]
            cells = [f"**{t}**" if (r, c) in bold else t for c, t in enumerate(cells)]
            lines.append("| " + " | ".join(cells) + " |")
        lines += [""] + [f"{n}  " for n in self.notes]
        return "\n".join(lines).rstrip() + "\n"

    def csv(self) -> str:
        """Numbers unformatted (rounded to 4 decimals); missing cells are empty."""
        buf = io.StringIO()
        writer = csv.writer(buf, lineterminator="\n")
        writer.writerow(self.header)
        for row in self.rows:
            writer.writerow(["" if v is None else round(float(v), 4) if isinstance(v, float) else v for v in row])
        return buf.getvalue()


# ----------------------------------------------------------------------------- loading
def _label_of(config: dict[str, Any], path: Path) -> str:
    return str(config.get("label") or config.get("policy_type") or path.stem)


def _suite_summaries(results: dict[str, Any], path: Path) -> dict[str, Any]:
    """The file's per-suite numbers, recomputed from its trial records when it has them
    (so metrics added after the file was written, like the closest approach, appear)."""
    trials = results.get("trials")
    if not trials:
        return results["suites"]
    try:
        return summarize_trials(trials)
    except (KeyError, TypeError, ValueError) as exc:
        raise ValueError(f"{path}: malformed trial records ({type(exc).__name__}: {exc})") from None


def collect_models(paths: Sequence[str | os.PathLike]) -> list[Model]:
    """Load results files and merge them by label (order of first appearance)."""
    if not paths:
        raise ValueError("no results files given")
    models: dict[str, Model] = {}
    for raw in paths:
        path = Path(raw)
        results = load_results(path)
        config = results.get("config", {})
        label = _label_of(config, path)
        model = models.setdefault(label, Model(label))
        for tag in parse_ablation_tags(config.get("ablation")):
            if tag not in model.ablation:
                model.ablation.append(tag)
        for suite, entry in _suite_summaries(results, path).items():
            if suite in model.suites:
                print(f"warning: {path}: suite {suite!r} of {label!r} given twice; "
                      "using this file's numbers", file=sys.stderr)
            model.suites[suite] = entry
        model.sources.append((str(path), config))
    return list(models.values())


# ----------------------------------------------------------------------------- helpers
def task_title(task_id: str, models: Iterable[Model] = ()) -> str:
    """A task's display name: the results' `name` if any, else 'phone_on_hand' -> 'Phone on hand'."""
    for m in models:
        for entry in m.suites.values():
            name = entry["tasks"].get(task_id, {}).get("name")
            if name:
                return str(name)
    text = task_id.replace("_", " ").replace("-", " ").strip()
    return text[:1].upper() + text[1:]


def _tasks(models: Sequence[Model], suites: Sequence[str]) -> list[str]:
    """Union of the task ids evaluated in `suites`, in order of first appearance."""
    seen: dict[str, None] = {}
    for m in models:
        for s in suites:
            seen.update(dict.fromkeys(m.suites.get(s, {}).get("tasks", {})))
    return list(seen)


def _trials_note(models: Sequence[Model], suites: Sequence[str]) -> str:
    counts = {
        m.label: sorted({int(t["trials"]) for s in suites for t in m.suites.get(s, {}).get("tasks", {}).values()})
        for m in models
    }
    counts = {k: v for k, v in counts.items() if v}
    if not counts:
        return f"No results for suite(s) {', '.join(suites)}."
    text = {k: str(v[0]) if len(v) == 1 else f"{v[0]}-{v[-1]}" for k, v in counts.items()}
    if len(set(text.values())) == 1:
        n = next(iter(text.values()))
        return (f"Success rate (%) [95% Wilson interval] (trials) over {n} trial{'' if n == '1' else 's'} "
                "per task.")
    return ("Success rate (%) [95% Wilson interval] (trials); trials per task: "
            + ", ".join(f"{k} {v}" for k, v in text.items()) + ".")


def _task_rows(models: Sequence[Model], columns: Sequence[tuple[Model, str]], suites: Sequence[str]) -> list[list[Cell]]:
    """Rows = tasks (+ average), one column per (model, suite)."""
    rows: list[list[Cell]] = [
        [task_title(task, models)] + [m.rate(s, task) for m, s in columns] for task in _tasks(models, suites)
    ]
    rows.append(["Average success rate"] + [m.rate(s) for m, s in columns])
    return rows


# ----------------------------------------------------------------------------- tables
def table_in_distribution(models: Sequence[Model]) -> Table:
    columns = [(m, ID_DIRECT) for m in models] + [(m, ID_INTENTION) for m in models]
    n = len(models)
    return Table(
        name="table1_in_distribution",
        title="Table I: in-distribution tasks, direct and intention instructions",
        header=["Task"] + [f"Direct: {m.label}" for m in models] + [f"Intention: {m.label}" for m in models],
        rows=_task_rows(models, columns, [ID_DIRECT, ID_INTENTION]),
        bold_in_row=[list(range(1, n + 1)), list(range(n + 1, 2 * n + 1))],
        notes=[_trials_note(models, [ID_DIRECT, ID_INTENTION])],
    )


def table_unseen(models: Sequence[Model]) -> Table:
    return Table(
        name="unseen_instruction",
        title="Unseen instructions (the chart's data)",
        header=["Task"] + [m.label for m in models],
        rows=_task_rows(models, [(m, UNSEEN) for m in models], [UNSEEN]),
        bold_in_row=[list(range(1, len(models) + 1))],
        notes=[_trials_note(models, [UNSEEN])],
    )


def table_novel(models: Sequence[Model]) -> Table:
    tasks = _tasks(models, [NOVEL])
    return Table(
        name="novel_object",
        title="Novel-object manipulation",
        header=["Model"] + [task_title(t, models) for t in tasks] + ["Average"],
        rows=[[m.label] + [m.rate(NOVEL, t) for t in tasks] + [m.rate(NOVEL)] for m in models],
        bold_in_column=list(range(1, len(tasks) + 2)),
        notes=[_trials_note(models, [NOVEL])],
    )


def _mean_inference_s(model: Model, suites: Sequence[str]) -> float | None:
    """Per-call inference time over `suites`, weighted by calls (or trials in older files)."""
    entries = [model.suites[s] for s in suites if s in model.suites and "mean_inference_s" in model.suites[s]]
    weights = [float(e.get("inference_calls", e["trials"])) for e in entries]
    if not entries or sum(weights) == 0:
        return None
    return sum(float(e["mean_inference_s"]) * w for e, w in zip(entries, weights)) / sum(weights)


def table_hri(models: Sequence[Model]) -> Table:
    return Table(
        name="hri",
        title="Human-robot interaction",
        header=["Model", f"Static hand ({HRI_STATIC})", f"Moving hand ({HRI_MOVING})", "Average inference time (s)"],
        rows=[[m.label, m.rate(HRI_STATIC), m.rate(HRI_MOVING), _mean_inference_s(m, [HRI_STATIC, HRI_MOVING])]
              for m in models],
        formats={3: ".3f"},
        bold_in_column=[1, 2],
        notes=[_trials_note(models, [HRI_STATIC, HRI_MOVING]),
               "Inference time: mean wall time of one policy call (one action chunk)."],
    )


def table_splits(models: Sequence[Model]) -> Table:
    """Each suite's dev and test success rates side by side (docs/evaluation.md)."""
    n = len(models)
    return Table(
        name="dev_and_test",
        title="Dev and test splits",
        header=["Suite"] + [f"Dev: {m.label}" for m in models] + [f"Test: {m.label}" for m in models],
        rows=[[s] + [m.rate(s) for m in models] + [m.rate(s + TEST_SUFFIX) for m in models] for s in EVAL_SUITES],
        bold_in_row=[list(range(1, n + 1)), list(range(n + 1, 2 * n + 1))],
        notes=["Success rate (%) [95% Wilson interval] (trials). Dev suites are the ones every design "
               "choice was made on; test suites are frozen and never tuned on (docs/evaluation.md)."],
    )


def table_progress(models: Sequence[Model]) -> Table:
    suites = [s for s in EVAL_SUITES if any(s in m.suites for m in models)]

    def closest_cm(m: Model, suite: str) -> float | None:
        metres = m.value(suite, "closest_approach_m")
        return None if metres is None else 100.0 * metres

    n = len(models)
    return Table(
        name="progress",
        title="Partial progress: grasp rate, placed rate and closest approach per suite",
        header=["Suite"] + [f"Grasp %: {m.label}" for m in models] + [f"Placed %: {m.label}" for m in models]
        + [f"Closest cm: {m.label}" for m in models],
        rows=[[s] + [m.rate(s, metric="grasp_rate") for m in models] + [m.rate(s, metric="placed_rate") for m in models]
              + [closest_cm(m, s) for m in models] for s in suites],
        bold_in_row=[list(range(1, n + 1)), list(range(n + 1, 2 * n + 1))],
        notes=["Grasp rate (%): trials in which the target object was grasped at some point, "
               "whether or not it was then placed. Placed rate (%): trials in which the target was "
               "on / in the placement object at some point, whether or not it was released there "
               "and came to rest (success needs both). Closest (cm): median over trials of the "
               "closest gripper-to-target distance. None is a metric of the paper; they show "
               "progress where success rates are low."],
    )


def table_ablation(models: Sequence[Model], tags: dict[str, str], name: str, title: str) -> Table:
    """Columns: one per (tag, model carrying it); a tag nobody carries is a '-' column."""
    columns: list[tuple[str, Model | None]] = []
    for tag, tag_title in tags.items():
        carriers = [m for m in models if tag in m.ablation]
        if not carriers:
            columns.append((tag_title, None))
        for m in carriers:
            columns.append((tag_title if len(carriers) == 1 else f"{tag_title} ({m.label})", m))
    carriers = [m for _, m in columns if m is not None]
    tasks = _tasks(carriers, [ABLATION_SUITE])
    rows: list[list[Cell]] = [
        [task_title(t, carriers)] + [m.rate(ABLATION_SUITE, t) if m else None for _, m in columns] for t in tasks
    ]
    rows.append(["Average success rate"] + [m.rate(ABLATION_SUITE) if m else None for _, m in columns])
    return Table(
        name=name,
        title=title,
        header=["Task"] + [h for h, _ in columns],
        rows=rows,
        bold_in_row=[list(range(1, len(columns) + 1))],
        notes=[_trials_note(carriers, [ABLATION_SUITE]) if carriers else
               "No results carry these ablation tags (set them with `intentionvla eval --ablation`).",
               f"Evaluated on the {ABLATION_SUITE} suite."],
    )


def build_tables(models: Sequence[Model]) -> list[Table]:
    return [
        table_splits(models),
        table_in_distribution(models),
        table_unseen(models),
        table_novel(models),
        table_hri(models),
        table_progress(models),
        table_ablation(models, PRETRAIN_ABLATIONS, "ablation_pretraining", "Ablation: pretraining data"),
        table_ablation(models, FINETUNE_ABLATIONS, "ablation_finetuning", "Ablation: fine-tuning strategy"),
    ]


# ----------------------------------------------------------------------------- chart
def plot_grouped_bars(table: Table, title: str) -> bytes:
    """A grouped bar chart (x = the table's rows, one bar per column) as PNG bytes."""
    from matplotlib.figure import Figure  # Figure + savefig uses Agg; no pyplot state

    groups = [str(row[0]) for row in table.rows]
    series = table.header[1:]
    width = 0.8 / max(len(series), 1)
    fig = Figure(figsize=(max(6.0, 1.3 * len(groups)), 4.0), dpi=100)
    ax = fig.subplots()
    for i, name in enumerate(series):
        xs = [g + (i - (len(series) - 1) / 2) * width for g in range(len(groups))]
        points = [(x, row[i + 1]) for x, row in zip(xs, table.rows) if isinstance(row[i + 1], float)]
        bars = ax.bar([p[0] for p in points], [p[1] for p in points], width, label=name)
        ax.bar_label(bars, fmt="%.0f", fontsize=7)
    ax.set_xticks(range(len(groups)), groups, rotation=20, ha="right", fontsize=8)
    ax.set_ylabel("Success rate (%)")
    ax.set_ylim(0, 105)
    ax.set_title(title)
    ax.legend(fontsize=8)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    return buf.getvalue()


# ----------------------------------------------------------------------------- report
def _sources_markdown(models: Sequence[Model]) -> str:
    keys = ("policy", "policy_type", "suites", "trials", "seed", "steps_per_chunk", "steps_per_chunk_from",
            "temporal_ensemble", "max_steps", "instructions", "date", "command")
    lines = ["### Sources", ""]
    for m in models:
        for path, config in m.sources:
            lines.append(f"- **{m.label}** from `{path}`")
            lines += [f"  - {k}: `{config[k]}`" for k in keys if config.get(k) is not None]
            for k in ("versions", "hardware"):
                if isinstance(config.get(k), dict):
                    lines.append(f"  - {k}: " + ", ".join(f"{a} {b}" for a, b in config[k].items()))
    return "\n".join(lines) + "\n"


def _write(path: Path, content: str | bytes) -> None:
    with atomic_path(path) as tmp:
        tmp.write_bytes(content.encode() if isinstance(content, str) else content)


def build_report(paths: Sequence[str | os.PathLike], out_dir: str | os.PathLike) -> str:
    """Write report.md, one CSV per table and unseen_instruction.png to out_dir; return the Markdown."""
    out = Path(out_dir)
    models = collect_models(paths)
    tables = build_tables(models)
    parts = ["# IntentionVLA evaluation report", ""]
    for table in tables:
        _write(out / f"{table.name}.csv", table.csv())
        parts.append(table.markdown())
        if table.name == "unseen_instruction":
            if any(m.rate(UNSEEN) is not None for m in models):
                _write(out / "unseen_instruction.png", plot_grouped_bars(table, "Performance on unseen instructions"))
                parts.append("![Unseen instructions](unseen_instruction.png)\n")
            else:
                (out / "unseen_instruction.png").unlink(missing_ok=True)  # stale chart
    parts.append(_sources_markdown(models))
    markdown = "\n".join(parts)
    _write(out / "report.md", markdown)
    return markdown
