"""Inference: the KV-cached reasoning -> queries -> DDIM engine and its CLI.

The engine (torch, transformers) is imported on first use, so that importing
`intentionvla.infer.cli` (every `intentionvla` command) stays fast.
"""
from __future__ import annotations

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from .engine import TIMING_KEYS, InferenceEngine, InferenceResult

__all__ = ["TIMING_KEYS", "InferenceEngine", "InferenceResult"]


def __getattr__(name: str) -> Any:
    if name in __all__:
        from . import engine

        return getattr(engine, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
