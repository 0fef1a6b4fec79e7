"""Exports of hsim episodes to the formats other tools read (:mod:`hsim.export.lerobot`)."""
