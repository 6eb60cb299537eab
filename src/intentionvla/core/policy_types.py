"""The policy types, one entry each: what reasoning precedes the action path, what stage 1
trains, how long greedy reasoning may run, whether it is decoded under the compact grammar,
and which action expert turns the VLM into actions. A new baseline is one entry here (plus
its tests); the trainer, the inference engine and the CLI read these fields instead of
switching on the name.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from .prompts import INSTRUCTION_ONLY, PROMPTS

STAGE1_FORMATS = ("intention", "spatial", "compact")  # IntentionVLA's three reasoning formats
# The action experts (model.modeling_intentionvla builds them):
#   "dit": learnable queries -> their VLM states -> connector -> DiT, DDIM (the paper's, and CogACT's)
#   "pi0": pi0's flow-matching expert attending to the VLM's per-layer keys and values of
#          [image; instruction], 10 Euler steps (model.pi0_expert), no queries
ACTION_EXPERTS = ("dit", "pi0")


@dataclass(frozen=True)
class PolicyType:
    name: str
    reasoning: str | None  # the format decoded before the queries (a key of prompts.PROMPTS); None: none
    stage1_formats: tuple[str, ...]  # what stage 1 trains the VLM on (prompts.PROMPTS keys)
    max_reasoning_tokens: int  # the greedy decoding budget
    grammar: bool  # decoded under the compact grammar (core.grammar) when the checkpoint has a vocabulary
    action_expert: str = "dit"  # one of ACTION_EXPERTS

    def __post_init__(self) -> None:
        if self.action_expert not in ACTION_EXPERTS:
            raise ValueError(f"action_expert must be one of {list(ACTION_EXPERTS)}, got {self.action_expert!r}")
        if self.action_expert == "pi0" and self.reasoning is not None:
            raise ValueError("the pi0 expert reads the [image; instruction] prefix: no reasoning before it")

    @property
    def uses_reasoning(self) -> bool:
        return self.reasoning is not None

    @property
    def names_pair(self) -> bool:
        """Does its reasoning name what moves and where it goes (core.grammar.named_pair): the
        compact reasoning and ECoT's chain, which ends with it."""
        return self.reasoning in ("compact", "ecot")

    @property
    def prompt_template(self) -> str:
        """The user turn of the action path: the reasoning format's prompt, or the bare instruction."""
        return PROMPTS[self.reasoning] if self.reasoning else INSTRUCTION_ONLY


POLICY_TYPES: dict[str, PolicyType] = {t.name: t for t in (
    # reasoning -> queries -> DiT (the paper's method): the compact reasoning, under its grammar
    PolicyType("intentionvla", "compact", STAGE1_FORMATS, 32, grammar=True),
    # the embodied chain of thought (intention + spatial + the paired move) before the actions
    PolicyType("ecot", "ecot", ("ecot",), 256, grammar=False),
    # CogACT-style: the queries follow the instruction, no reasoning
    PolicyType("action-only", None, STAGE1_FORMATS, 0, grammar=False),
    # pi0-style: action-centric, a flow-matching expert on the VLM's [image; instruction]
    # keys and values. Stage 1 trains its VLM on the spatial format alone (a one-line goal,
    # the gripper's point, the target's box, the motion tokens): the grounding pi0's
    # pretrained VLM brings and the small backbone's untrained projector lacks; no
    # intention chain, no compact reasoning (docs/training.md)
    PolicyType("pi0", None, ("spatial",), 0, grammar=False, action_expert="pi0"),
)}


PolicyTypeName = Literal[tuple(POLICY_TYPES)]  # a config field's type: the generated CLI offers (and checks) these


def get_policy_type(name: str) -> PolicyType:
    """The registry entry for `name`, or a ValueError listing the known ones."""
    if name not in POLICY_TYPES:
        raise ValueError(f"policy_type must be one of {list(POLICY_TYPES)}, got {name!r}")
    return POLICY_TYPES[name]
