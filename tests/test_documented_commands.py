"""Every `intentionvla` command the README and docs/ show (eval, ladder, train and its
steps, sim, annotate, infer, serve, report) parses with the CLI generated from its run
config (core.run_config), so the documented recipes keep working as the configs change."""
from __future__ import annotations

import re
import shlex
from pathlib import Path

import pytest

from intentionvla.core.run_config import parse, pop_config

ROOT = Path(__file__).resolve().parents[1]
PLACEHOLDER = re.compile(r"(?:^|\s)[A-Z][A-Z0-9_]*(?:\s|$)")  # a word like DS or TYPE
COMMAND = re.compile(r"^\s*(?:\$ )?intentionvla (eval|ladder|report|annotate|infer|serve|"
                     r"sim (?:tasks|expert-eval|video|record|rollout)|"
                     r"train (?:stage1|stage2|resume|localizer|probe-image|collect-poses|collect-grounding)|"
                     r"train(?= --config)) ")


def _config(command: str):
    from intentionvla.annotate.cli import AnnotateConfig
    from intentionvla.eval.cli import ReportConfig
    from intentionvla.eval.config import EvalConfig
    from intentionvla.eval.rollout import RolloutConfig
    from intentionvla.infer.cli import InferConfig
    from intentionvla.ladder.run import LadderConfig
    from intentionvla.serve.cli import ServeConfig
    from intentionvla.sim import cli as sim
    from intentionvla.train import cli as train
    from intentionvla.train.pose_head import LocalizerConfig
    from intentionvla.train.recipe import TrainConfig
    from intentionvla.train.stage1 import Stage1Config
    from intentionvla.train.stage2 import Stage2Config

    return {"eval": EvalConfig, "ladder": LadderConfig, "report": ReportConfig, "annotate": AnnotateConfig,
            "infer": InferConfig, "serve": ServeConfig, "sim tasks": sim.TasksConfig,
            "sim expert-eval": sim.ExpertEvalConfig, "sim video": sim.VideoConfig, "sim record": sim.RecordConfig,
            "sim rollout": RolloutConfig, "train stage1": Stage1Config, "train stage2": Stage2Config,
            "train resume": train.ResumeConfig, "train localizer": LocalizerConfig,
            "train probe-image": train.ProbeImageConfig, "train collect-poses": train.CollectPosesConfig,
            "train collect-grounding": train.CollectGroundingConfig, "train": TrainConfig}[command]


def documented_commands() -> list[tuple[str, str, str]]:
    """(file:line, command words, the rest) of every complete command (no placeholders)."""
    found = []
    for path in [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]:
        lines = path.read_text().splitlines()
        for i, line in enumerate(lines):
            match = COMMAND.match(line)
            if not match:
                continue
            text, j = line, i
            while text.rstrip().endswith("\\") and j + 1 < len(lines):
                j += 1
                text = text.rstrip()[:-1] + " " + lines[j].strip()
            text = text.split("  #")[0].split(" # ")[0].strip().removeprefix("$ ")
            if any(mark in text for mark in ("[", "...", "|", "<", "`")) or PLACEHOLDER.search(text):
                continue  # a synopsis with placeholders (DS, TYPE, ...), or prose
            found.append((f"{path.name}:{i + 1}", match.group(1), text[len("intentionvla " + match.group(1)):]))
    return found


COMMANDS = documented_commands()


def test_the_docs_show_commands_of_every_kind():
    assert {kind for _, kind, _ in COMMANDS} >= {"eval", "ladder", "train", "train stage1", "train stage2", "annotate",
                                                 "serve", "sim expert-eval", "sim rollout", "train probe-image"}


@pytest.mark.parametrize(("where", "kind", "rest"), COMMANDS, ids=[w for w, _, _ in COMMANDS])
def test_a_documented_command_parses(where, kind, rest):
    from intentionvla.train.recipe import RECIPES

    words = shlex.split(rest)
    try:
        if kind in ("train", "ladder"):  # a named recipe: --config NAME, then its overrides
            words = pop_config(words, RECIPES)[1]
        parse(_config(kind), words, f"intentionvla {kind}")
    except SystemExit as exc:
        pytest.fail(f"{where}: `intentionvla {kind}{rest}` does not parse (exit {exc.code})")
