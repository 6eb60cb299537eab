"""Embodied intention reasoning annotation: intention chains, grounding, motion tokens and
compact reasoning over LeRobot v3.0 datasets (see docs/annotation.md)."""
