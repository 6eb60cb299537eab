"""Two-stage training (stage 1: reasoning cross-entropy; stage 2: diffusion on query
features), checkpointing with exact resume, and distributed launch (see docs/training.md)."""
