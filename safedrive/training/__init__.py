"""One training job: the trainer, the recorder, checkpoints, logs on disk, loggers, metrics and CPU budgets."""
