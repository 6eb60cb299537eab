"""Inference: the KV-cached reasoning -> queries -> DDIM engine and its CLI."""
from .engine import TIMING_KEYS, InferenceEngine, InferenceResult

__all__ = ["TIMING_KEYS", "InferenceEngine", "InferenceResult"]
