from __future__ import annotations

import os
from pathlib import Path

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")

REPO = Path(__file__).resolve().parents[1]
NUT_SCENE = REPO / "scenes" / "nut_assembly.xml"


@pytest.fixture(scope="session")
def nut_scene():
    from hsim.scene import load

    return load(NUT_SCENE)
