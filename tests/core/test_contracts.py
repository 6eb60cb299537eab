"""The ground floor's contracts: one grammar (write, read, enumerate), one prompt, one
policy-type registry, and a package graph without upward imports."""
import ast
from pathlib import Path

import pytest

from intentionvla.core.grammar import (
    DIRECTIONS, compact_object, compact_phrases, compact_text, humanize, is_compact)
from intentionvla.core.policy_types import POLICY_TYPES, get_policy_type
from intentionvla.core.prompts import PROMPTS, fill_prompt, prompt_for

SRC = Path(__file__).resolve().parents[2] / "src" / "intentionvla"


def test_the_grammar_writes_reads_and_enumerates_the_same_phrases():
    phrases = compact_phrases(["phone", "pencil_box"])
    assert len(phrases) == 2 * 27 == len(set(phrases))  # 26 directions + "stay at" per object
    assert all(is_compact(p) for p in phrases)
    assert {compact_object(p) for p in phrases} == {"phone", "pencil box"}
    assert compact_text("forward left up", "pencil box") in phrases and compact_text("", "phone") == "stay at phone"
    assert len(DIRECTIONS) == 26 and "forward left up" in DIRECTIONS
    for bad in ("move to phone", "move up left to phone", "move left  to phone", "stay at ", "go left to phone"):
        assert not is_compact(bad)
        with pytest.raises(ValueError, match="not a compact reasoning"):
            compact_object(bad)
    with pytest.raises(ValueError, match="not a direction"):
        compact_text("up left", "phone")
    with pytest.raises(ValueError, match="object names"):
        compact_phrases(["phone!"])
    assert humanize("Moving_Hand") == "moving hand"


def test_one_prompt_for_training_and_inference():
    """Stage 1 and the policy's user turn collapse an instruction's whitespace the same way
    (the policy's template did not, so a messy instruction asked something else)."""
    from intentionvla.model import build_tiny_policy

    messy, clean = "  Put the\n phone   on the hand ", "Put the phone on the hand"
    assert prompt_for("compact", messy) == prompt_for("compact", clean) == f"{clean}\nnext move:"
    policy = build_tiny_policy("intentionvla", ["move left to phone"], vocab_size=300)
    policy.config.prompt_template = get_policy_type("intentionvla").prompt_template
    assert policy.user_text(messy) == prompt_for("compact", clean)
    with pytest.raises(ValueError, match="instruction"):
        fill_prompt("no slot", clean)
    with pytest.raises(ValueError, match="unknown reasoning format"):
        prompt_for("summary", clean)


def test_the_policy_type_registry_is_what_every_stage_reads():
    from intentionvla.annotate.formats import REASONING_FORMATS
    from intentionvla.model import PolicyConfig

    assert set(REASONING_FORMATS) == set(PROMPTS)  # every format has a prompt and a renderer
    for kind in POLICY_TYPES.values():
        assert kind.reasoning is None or kind.reasoning in PROMPTS
        assert set(kind.stage1_formats) <= set(PROMPTS)
        config = PolicyConfig(policy_type=kind.name)
        assert config.reasoning_budget == kind.max_reasoning_tokens and config.uses_reasoning == kind.uses_reasoning
    assert get_policy_type("intentionvla").grammar and not get_policy_type("ecot").grammar
    with pytest.raises(ValueError, match="policy_type must be one of"):
        get_policy_type("pi-zero")
    from intentionvla.core.run_config import parse
    from intentionvla.train.stage1 import Stage1Config

    for name in POLICY_TYPES:  # the generated stage-1 CLI offers exactly the registry's types
        assert parse(Stage1Config, ["--out", "o", "--policy-type", name], "stage1").policy_type == name
    with pytest.raises(SystemExit):
        parse(Stage1Config, ["--out", "o", "--policy-type", "pi-zero"], "stage1")


# What each package may import (the ground floor first); top-level modules (cli, demo) may import anything.
ALLOWED = {
    "core": set(),
    "data": {"core"},
    "model": {"core", "data"},
    "sim": {"core", "data"},
    "annotate": {"core", "data"},
    "infer": {"core", "data", "model"},
    "train": {"core", "data", "model", "annotate", "eval"},  # eval: a recipe's refinement rolls the policy out
    "client": set(),  # the wire format and the websocket client: nothing of the server
    "serve": {"core", "data", "model", "infer", "client"},
    "eval": {"core", "data", "model", "infer", "sim", "client"},  # client: to evaluate a server
    "ladder": {"core", "data", "model", "sim", "annotate", "infer", "train", "eval"},
}


def _imported_packages(path: Path) -> set[str]:
    rel = path.relative_to(SRC)
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.level:
            parts = list(rel.parts[:-1])[: len(rel.parts) - node.level] + ([node.module] if node.module else [])
            found.add(".".join(parts))
        elif isinstance(node, ast.ImportFrom) and (node.module or "").startswith("intentionvla."):
            found.add(node.module.split(".", 1)[1])
        elif isinstance(node, ast.Import):
            found |= {a.name.split(".", 1)[1] for a in node.names if a.name.startswith("intentionvla.")}
    return {name.split(".")[0] for name in found if name}


def test_no_package_imports_one_above_it():
    upward = []
    for path in sorted(SRC.rglob("*.py")):
        package = path.relative_to(SRC).parts[0]
        if package not in ALLOWED:
            assert path.parent == SRC, f"{path}: a new package needs its place in ALLOWED"
            continue
        upward += [f"{path.relative_to(SRC)} imports {other}"
                   for other in _imported_packages(path) - ALLOWED[package] - {package}]
    assert not upward, upward
    assert set(ALLOWED) == {p.name for p in SRC.iterdir() if (p / "__init__.py").is_file()}


def _module_imports() -> dict[str, set[str]]:
    """Every module of the source tree -> the modules of it that it imports, function bodies
    included (a package's own __init__ re-exporting its modules is left out)."""
    def name(path: Path) -> str:
        parts = path.relative_to(SRC.parent).with_suffix("").parts
        return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)

    modules = {name(p): p for p in SRC.rglob("*.py")}
    graph = {}
    for module, path in modules.items():
        package = module if path.name == "__init__.py" else module.rsplit(".", 1)[0]
        found = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom):
                base = package.split(".")[: len(package.split(".")) - node.level + 1] if node.level else []
                target = ".".join(base + ([node.module] if node.module else []))
                found |= {target, *(f"{target}.{a.name}" for a in node.names)}
            elif isinstance(node, ast.Import):
                found |= {a.name for a in node.names}
        graph[module] = {m for m in found & set(modules) if m != module
                         and not (path.name == "__init__.py" and m.startswith(module + "."))}
    return graph


@pytest.mark.parametrize("package", ["model", "train"])
def test_no_modules_import_each_other_in_a_circle(package):
    """Within the model and the training stack, an import circle (e.g. hidden in a function
    body) would mean two modules that are one: none may exist."""
    graph = _module_imports()
    prefix = f"intentionvla.{package}"
    inside = {m: {d for d in deps if d.startswith(prefix)} for m, deps in graph.items() if m.startswith(prefix)}
    circles = []
    for start in inside:  # a path from a module back to itself
        seen, frontier = set(), set(inside[start])
        while frontier:
            if start in frontier:
                circles.append(start)
                break
            seen |= frontier
            frontier = {d for m in frontier for d in inside.get(m, ())} - seen
    assert not circles, sorted(circles)


def test_building_the_console_script_does_not_load_the_model_stack():
    """`intentionvla --help` imports every package's CLI; none may pull in transformers or
    diffusers (lazy package exports, core.lazy), which took it from about 11 s to under 1."""
    import subprocess
    import sys

    code = ("import sys, intentionvla.cli as c; c.build_parser(); "
            "print(sorted(m for m in ('transformers', 'diffusers', 'peft') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"
