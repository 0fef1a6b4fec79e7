"""What :func:`hsim.world.randomize.prepare_spec` added to a model, and the pristine values of what
:func:`hsim.world.randomize.apply` overwrites in it."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import mujoco
import numpy as np


@dataclass
class ModelDefaults:
    """Ids and the pristine values of everything apply() writes (copied arrays)."""

    light_ids: np.ndarray
    spare_ids: np.ndarray
    light: dict[str, np.ndarray]
    headlight: dict[str, np.ndarray | int]
    geom_ids: dict[str, np.ndarray]
    material_ids: dict[str, dict[str, int]]
    mat: dict[str, np.ndarray]
    geom_rgba: dict[str, np.ndarray]
    geom_matid: dict[str, np.ndarray]
    cam_id: int
    cam: dict[str, Any]
    clutter_body_ids: list[dict[str, int]]
    clutter_geom_ids: list[dict[str, int]]
    body: dict[str, np.ndarray]
    geom: dict[str, np.ndarray]


@dataclass(frozen=True)
class RandomizationHandles:
    """Names of what :func:`prepare_spec` found and added; resolved to ids in :func:`apply`.

    Attributes:
        lights: the listed scene lights (names or model ids).
        spare_lights: added inactive lights, one per possible extra light.
        surface_geoms: group name -> geom names its patterns matched.
        surface_materials: group name -> {choice: added material}, the choice being "plain", a
            PNG path, or "original:<scene material>" for the group's copy of that material.
        camera: the camera that may move, or None.
        clutter_bodies: per slot, shape -> parked body name (each holds one geom).
    """

    lights: tuple[str | int, ...] = ()
    headlight: bool = False
    spare_lights: tuple[str, ...] = ()
    surface_geoms: Mapping[str, tuple[str, ...]] = field(default_factory=dict)
    surface_materials: Mapping[str, Mapping[str, str]] = field(default_factory=dict)
    camera: str | None = None
    clutter_bodies: tuple[Mapping[str, str], ...] = ()
    # model -> the values apply() overwrites, as they were the first time it saw that model
    _defaults: dict[int, tuple[mujoco.MjModel, ModelDefaults]] = field(default_factory=dict, compare=False, repr=False)

    def __getstate__(self) -> dict[str, Any]:  # the snapshot is per model and process: never pickled
        return {k: v for k, v in self.__dict__.items() if k != "_defaults"}

    def __setstate__(self, state: dict[str, Any]) -> None:
        for k, v in {**state, "_defaults": {}}.items():
            object.__setattr__(self, k, v)


__all__ = ["ModelDefaults", "RandomizationHandles"]
