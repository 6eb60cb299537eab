"""The user turn a policy is asked with, defined once for annotation samples, training and
inference: `fill_prompt(template, instruction)`. The stage-1 formats' templates are
`PROMPTS`; a policy's template (PolicyConfig.prompt_template) is its reasoning format's.
Whitespace in an instruction is collapsed, so "Put  the phone\\n" asks what "Put the phone"
asks, in training and at inference alike.
"""
from __future__ import annotations

INSTRUCTION_ONLY = "{instruction}"
PROMPTS = {
    "intention": "{instruction}\nintention:",
    "spatial": "{instruction}\nspatial:",
    "compact": "{instruction}\nnext move:",
    "ecot": "{instruction}\nreasoning:",
}


def check_template(template: str) -> str:
    """Return `template`, or raise ValueError when it lacks the {instruction} slot."""
    if "{instruction}" not in template:
        raise ValueError(f"a prompt template must contain '{{instruction}}', got {template!r}")
    return template


def fill_prompt(template: str, instruction: str) -> str:
    """The user text: `template` with the instruction, its whitespace collapsed."""
    return check_template(template).format(instruction=" ".join(str(instruction).split()))


def prompt_for(kind: str, instruction: str) -> str:
    """The prompt of a reasoning format (a key of PROMPTS)."""
    if kind not in PROMPTS:
        raise ValueError(f"unknown reasoning format {kind!r} (one of {sorted(PROMPTS)})")
    return fill_prompt(PROMPTS[kind], instruction)
