"""hsim's version (written into every checkpoint and log)."""

__version__ = "0.1.0"
