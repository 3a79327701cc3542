"""Training engine: one trainer, family-specific tasks, checkpoints."""
