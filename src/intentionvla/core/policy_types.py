"""The policy types, one entry each: what reasoning precedes the action queries, what
stage 1 trains, how long greedy reasoning may run and whether it is decoded under the
compact grammar. A new baseline is one entry here (plus its tests); the trainer, the
inference engine and the CLI read these fields instead of switching on the name.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from .prompts import INSTRUCTION_ONLY, PROMPTS

STAGE1_FORMATS = ("intention", "spatial", "compact")  # IntentionVLA's three reasoning formats


@dataclass(frozen=True)
class PolicyType:
    name: str
    reasoning: str | None  # the format decoded before the queries (a key of prompts.PROMPTS); None: none
    stage1_formats: tuple[str, ...]  # what stage 1 trains the VLM on (prompts.PROMPTS keys)
    max_reasoning_tokens: int  # the greedy decoding budget
    grammar: bool  # decoded under the compact grammar (core.grammar) when the checkpoint has a vocabulary

    @property
    def uses_reasoning(self) -> bool:
        return self.reasoning is not None

    @property
    def prompt_template(self) -> str:
        """The user turn of the action path: the reasoning format's prompt, or the bare instruction."""
        return PROMPTS[self.reasoning] if self.reasoning else INSTRUCTION_ONLY


POLICY_TYPES: dict[str, PolicyType] = {t.name: t for t in (
    # reasoning -> queries -> DiT (the paper's method): the compact reasoning, under its grammar
    PolicyType("intentionvla", "compact", STAGE1_FORMATS, 32, grammar=True),
    # the embodied chain of thought (intention + spatial) before the actions
    PolicyType("ecot", "ecot", ("ecot",), 256, grammar=False),
    # CogACT-style: the queries follow the instruction, no reasoning
    PolicyType("action-only", None, STAGE1_FORMATS, 0, grammar=False),
)}


PolicyTypeName = Literal[tuple(POLICY_TYPES)]  # a config field's type: the generated CLI offers (and checks) these


def get_policy_type(name: str) -> PolicyType:
    """The registry entry for `name`, or a ValueError listing the known ones."""
    if name not in POLICY_TYPES:
        raise ValueError(f"policy_type must be one of {list(POLICY_TYPES)}, got {name!r}")
    return POLICY_TYPES[name]
