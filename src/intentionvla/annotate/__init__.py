"""Embodied intention reasoning annotation: intention chains, the spatial modules (end
effector, object boxes), motion tokens and compact reasoning over LeRobot v3.0 datasets
(see docs/annotation.md)."""
