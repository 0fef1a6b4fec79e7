"""Gymnasium ids of hsim's tasks, derived from the scenes that have a task file: ``scenes/<name>.xml`` with
``scenes/<name>.task.json`` beside it is ``hsim/<Name>-v0`` (``nut_assembly`` -> ``hsim/NutAssembly-v0``).

:func:`register_envs` runs on ``import hsim`` (when Gymnasium is installed), so
``gymnasium.make("hsim/NutAssembly-v0")`` works after it.
"""

from __future__ import annotations

from pathlib import Path

SCENES_DIR = Path(__file__).resolve().parents[2] / "scenes"
ENTRY_POINT = "hsim.envs.env:HsimEnv"
NAMESPACE = "hsim"
VERSION = 0


def env_id(scene_path: Path) -> str:
    """``scenes/nut_assembly.xml`` -> ``hsim/NutAssembly-v0``."""
    name = "".join(part[:1].upper() + part[1:] for part in Path(scene_path).stem.split("_") if part)
    return f"{NAMESPACE}/{name}-v{VERSION}"


def task_scenes(folder: Path = SCENES_DIR) -> dict[str, Path]:
    """``{id: scene file}`` of every scene in ``folder`` with a task file beside it, sorted by id."""
    found = {}
    for task_file in Path(folder).glob("*.task.json"):
        scene = task_file.with_name(task_file.name.removesuffix(".task.json") + ".xml")
        if scene.is_file():
            found[env_id(scene)] = scene
    return dict(sorted(found.items()))


def register_envs(folder: Path = SCENES_DIR) -> list[str]:
    """Register one id per task scene with Gymnasium (ids already registered are kept); returns the ids."""
    import gymnasium

    ids = []
    for eid, scene in task_scenes(folder).items():
        if eid not in gymnasium.registry:
            gymnasium.register(id=eid, entry_point=ENTRY_POINT, kwargs={"scene": str(scene)})
        ids.append(eid)
    return ids
