"""Demonstrations to a checkpoint: record oracle episodes, label them from their logs, train
(:mod:`hsim.demos.train`; its resumable state beside the checkpoint: :mod:`hsim.demos.train_state`)."""
