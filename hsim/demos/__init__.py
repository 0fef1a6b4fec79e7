"""Demonstrations to a checkpoint: record oracle episodes, label them from their logs, train."""
