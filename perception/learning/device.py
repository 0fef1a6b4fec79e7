"""Where torch runs: ``--device auto|cpu|cuda[:N]`` for training and inference.

``auto`` is CUDA when torch sees a GPU (in a Ray worker: one Ray reserved for it), else the CPU. Maths and
read-outs stay on the CPU: a model's outputs are brought back with ``.cpu()`` before any numpy.
"""

from __future__ import annotations

import torch

#: The names ``--device`` takes (``cuda:N`` too).
DEVICES = ("auto", "cpu", "cuda")


def resolve_device(name: str) -> torch.device:
    """The torch device of ``name``; ValueError (naming it and the fix) for an unknown or absent one."""
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name == "cpu":
        return torch.device("cpu")
    if name == "cuda" or (name.startswith("cuda:") and name[5:].isdigit()):
        if not torch.cuda.is_available():
            raise ValueError(f"device {name!r}: torch sees no CUDA GPU here; use --device cpu or auto")
        return torch.device(name)
    raise ValueError(f"unknown device {name!r}; choose auto, cpu, cuda or cuda:N")


def model_device(model: torch.nn.Module) -> torch.device:
    """The device of a model's parameters (the CPU for a model without any)."""
    return next((p.device for p in model.parameters()), torch.device("cpu"))


__all__ = ["DEVICES", "model_device", "resolve_device"]
