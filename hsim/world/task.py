"""Task specifications: the data next to a scene that says what to do in it.

A task file (``scenes/<scene>.task.json``) names the robot's joints and
actuators, the perception camera, the objects and their randomised placement
(robosuite's ranges), the keypoints perception predicts, the ordered sub-tasks
and the success rule. Nothing in the loop is specific to one task: a second
scene only needs a second task file (plus, where it needs a new motion or a new
success rule, one module in :mod:`hsim.actions` or :mod:`hsim.success`).

The robot block is :class:`controllers.RobotConfig`'s fields: the one
description of the robot, which the controllers bind to the model.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from enum import Enum
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from hsim.errors import InvalidTask, SceneNotFound
from perception.geometry.heightmap import HeightmapError, HeightmapSpec
from perception.geometry.fixture_fit import FixtureTop
from perception.geometry.rigid_keypoints import ApartPair, RigidPair
from hsim.success import SuccessRule, success_rule_from_dict
from hsim.success.base import require

MAX_CAMERA_PX = 2048  # the largest task camera side: an offscreen frame software GL always makes

if TYPE_CHECKING:
    from controllers import RobotConfig


def _range(values: Any, where: str) -> tuple[float, float]:
    lo, hi = (float(v) for v in values)
    if not lo <= hi:
        raise InvalidTask(f"{where}: range [{lo}, {hi}] has min > max")
    return lo, hi


class ObjectState(str, Enum):
    """Where a task object stands in the task: the state its sub-tasks' primitives require and leave."""

    FREE = "free"
    HELD = "held"
    PLACED = "placed"


@dataclass(frozen=True)
class CameraSpec:
    """Which MJCF camera perception uses, and at what resolution (pixels).

    Attributes:
        name: the MJCF camera.
        width / height: its frames, pixels (multiples of 8).
        heightmap: the world grid of a heightmap view of this camera (perception.geometry.views), or None.
    """

    name: str
    width: int
    height: int
    heightmap: HeightmapSpec | None = None

    def __post_init__(self) -> None:
        if self.width <= 0 or self.height <= 0 or self.width % 8 or self.height % 8:
            raise InvalidTask(f"camera {self.name!r}: resolution {self.width}x{self.height} must be positive multiples of 8")
        if max(self.width, self.height) > MAX_CAMERA_PX:
            raise InvalidTask(f"camera {self.name!r}: resolution {self.width}x{self.height} is over "
                              f"{MAX_CAMERA_PX} px a side (the offscreen frame and the network would not fit)")


@dataclass(frozen=True)
class PlacementSpec:
    """robosuite's UniformRandomSampler for one object (metres, radians, world frame).

    ``rest_z_m``: the object's body height once it rests on its surface (default: 1 cm above the reference
    surface, a nut's); an object more than 2 cm above it next to the gripper counts as held.
    """

    x_range_m: tuple[float, float]
    y_range_m: tuple[float, float]
    yaw_range_rad: tuple[float, float]
    reference_pos_m: tuple[float, float, float]
    z_offset_m: float
    bottom_offset_z_m: float
    top_offset_z_m: float
    horizontal_radius_m: float
    rest_z_m: float | None = None

    @property
    def resting_z_m(self) -> float:
        """The body's height at rest (see ``rest_z_m``)."""
        return self.reference_pos_m[2] + 0.01 if self.rest_z_m is None else self.rest_z_m


@dataclass(frozen=True)
class FixtureSpec:
    """A body without a joint that the episode's reset moves (a peg): where it may go, world frame.

    Attributes:
        name / body: the fixture and its MJCF body (its z and everything but x, y and yaw stay as compiled).
        x_range_m / y_range_m: offsets from ``reference_xy_m``, metres.
        yaw_range_rad: rotation about world z, radians.
        reference_xy_m: the centre the ranges are relative to (the table centre).
        horizontal_radius_m: its footprint's radius, kept clear of every object's.
    """

    name: str
    body: str
    x_range_m: tuple[float, float]
    y_range_m: tuple[float, float]
    yaw_range_rad: tuple[float, float]
    reference_xy_m: tuple[float, float]
    horizontal_radius_m: float

    def __post_init__(self) -> None:
        if not (math.isfinite(self.horizontal_radius_m) and self.horizontal_radius_m >= 0):
            raise InvalidTask(f"fixture {self.name!r}: horizontal_radius_m must be >= 0")


@dataclass(frozen=True)
class ObjectSpec:
    name: str
    body: str
    joint: str
    placement: PlacementSpec
    grasp_offset_m: float = 0.0


@dataclass(frozen=True)
class KeypointSpec:
    """A 3D point perception predicts: a site, or a body origin plus an offset in the body frame."""

    name: str
    body: str
    site: str | None = None
    offset_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    # Back-project onto the plane z = plane_z_m instead of using depth (for a
    # keypoint with no surface at its pixel, like the centre of a nut's hole).
    plane_z_m: float | None = None
    # The body looks the same turned by 2 pi / symmetry_order about world z (a square peg: 4), so this
    # keypoint is any one of its symmetric copies about the body origin (perception may name any of them).
    symmetry_order: int = 1
    # Visible when the segmentation shows the keypoint's body within this many
    # pixels of its projection (larger for a keypoint in a hole).
    visibility_window_px: int = 1
    # The keypoint lies this far below the surface the camera sees at its pixel
    # (a nut's handle site is at mid-thickness, 1 cm under the handle's top face):
    # back-projection finds the surface height from depth, then meets the ray
    # with the plane this much lower.
    below_surface_m: float = 0.0


@dataclass(frozen=True)
class SubtaskSpec:
    """One step of the task: a primitive on an object at keypoints.

    Attributes:
        park_after: whether the arm goes back to its parking posture after the step succeeds (None: as the
            primitive does by default; a pick does not, a place does). A wide reset parks after a pick too, so
            that the hand holding the nut does not hide the peg from the camera.
        target_offset_m: where the step acts, from its first keypoint, world frame, m (default: at it). A
            drop over an empty bin quadrant is seen at a feature the camera can find (the crossing of the
            bin's dividers) and released this far from it. Only a primitive that declares it takes one
            (:func:`hsim.scene.validation.check_task`).
    """

    name: str
    primitive: str
    object: str
    keypoints: tuple[str, ...]
    park_after: bool | None = None
    target_offset_m: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        if not self.keypoints:
            raise InvalidTask(f"sub-task {self.name!r}: names no keypoints")
        if len(self.target_offset_m) != 3 or not all(math.isfinite(v) for v in self.target_offset_m):
            raise InvalidTask(f"sub-task {self.name!r}: target_offset_m must be 3 finite numbers, "
                              f"got {list(self.target_offset_m)}")

    def target_world_m(self, keypoint_world_m: np.ndarray) -> np.ndarray:
        """(3,) world m: the point this step acts at, given its first keypoint's world point."""
        return np.asarray(keypoint_world_m, dtype=float) + np.asarray(self.target_offset_m, dtype=float)


@dataclass(frozen=True)
class Task:
    name: str
    description: str
    robot: RobotConfig
    camera: CameraSpec
    table_body: str
    table_top_z_m: float
    objects: tuple[ObjectSpec, ...]
    keypoints: tuple[KeypointSpec, ...]
    subtasks: tuple[SubtaskSpec, ...]
    success: SuccessRule
    time_limit_s: float
    source: Path | None = field(default=None, compare=False)
    # bodies the reset moves (pegs), sampled before the objects; and the least distance between two of them
    fixtures: tuple[FixtureSpec, ...] = ()
    min_fixture_distance_m: float = 0.0
    # keypoints on one rigid body and their distance, measured on the compiled scene by
    # hsim.scene.load (empty for a task read without its scene)
    rigid_pairs: tuple[RigidPair, ...] = field(default=(), compare=False)
    # keypoints on two different fixtures and their least distance (from min_fixture_distance_m), likewise
    apart_pairs: tuple[ApartPair, ...] = field(default=(), compare=False)
    # fixtures' top faces (shape, height) and their keypoints on them, likewise
    fixture_tops: tuple[FixtureTop, ...] = field(default=(), compare=False)

    def __post_init__(self) -> None:
        kp_names = {k.name for k in self.keypoints}
        obj_names = {o.name for o in self.objects}
        if len(kp_names) != len(self.keypoints):
            raise InvalidTask("keypoints: duplicate names")
        for st in self.subtasks:
            if st.object not in obj_names:
                raise InvalidTask(f"sub-task {st.name!r}: object {st.object!r} is not among the objects {sorted(obj_names)}")
            for k in st.keypoints:
                if k not in kp_names:
                    raise InvalidTask(f"sub-task {st.name!r}: keypoint {k!r} is not among the keypoints {sorted(kp_names)}")
        for obj in self.success.objects:
            if obj not in obj_names:
                raise InvalidTask(f"success: object {obj!r} is not among the objects {sorted(obj_names)}")
        if len({f.name for f in self.fixtures}) != len(self.fixtures):
            raise InvalidTask("fixtures: duplicate names")
        for k in self.keypoints:
            if k.symmetry_order < 1:
                raise InvalidTask(f"keypoint {k.name!r}: symmetry_order must be >= 1, got {k.symmetry_order}")
        if not (math.isfinite(self.min_fixture_distance_m) and self.min_fixture_distance_m >= 0):
            raise InvalidTask(f"min_fixture_distance_m must be >= 0, got {self.min_fixture_distance_m}")
        if not (math.isfinite(self.time_limit_s) and self.time_limit_s > 0):
            raise InvalidTask(f"time_limit_s must be a positive finite number, got {self.time_limit_s}")

    # -- look-ups ------------------------------------------------------------
    @property
    def keypoint_names(self) -> tuple[str, ...]:
        return tuple(k.name for k in self.keypoints)

    @property
    def subtask_names(self) -> tuple[str, ...]:
        return tuple(s.name for s in self.subtasks)

    def object(self, name: str) -> ObjectSpec:
        for o in self.objects:
            if o.name == name:
                return o
        raise KeyError(name)

    def keypoint_index(self, name: str) -> int:
        return self.keypoint_names.index(name)

    @property
    def keypoint_plane_z_m(self) -> np.ndarray:
        """(K,) the plane z of each keypoint that has one (a hole's centre), NaN for the others."""
        return np.array([np.nan if k.plane_z_m is None else k.plane_z_m for k in self.keypoints])

    def body_names(self) -> list[str]:
        """Every MJCF body the task refers to (checked against the scene at load)."""
        names = [self.table_body, *([self.robot.base_body] if self.robot.base_body else []), *self.robot.finger_bodies]
        names += [o.body for o in self.objects]
        names += [k.body for k in self.keypoints]
        names += list(self.success.target_bodies)
        names += [f.body for f in self.fixtures]
        return list(dict.fromkeys(names))


def _parse(raw: dict[str, Any], source: Path | None) -> Task:
    where = str(source) if source else "task"
    if not isinstance(raw, dict):
        raise InvalidTask(f"{where}: the task must be a JSON object, got {type(raw).__name__}")
    try:
        robot = _robot(require(raw, "robot", where), where)
        c = require(raw, "camera", where)
        camera = CameraSpec(name=str(c["name"]), width=int(c["width"]), height=int(c["height"]),
                            heightmap=_heightmap(c.get("heightmap"), f"{where}: camera.heightmap"))
        objects = []
        for o in require(raw, "objects", where):
            p = o["placement"]
            placement = PlacementSpec(
                x_range_m=_range(p["x_range_m"], f"{where}: object {o['name']} x_range_m"),
                y_range_m=_range(p["y_range_m"], f"{where}: object {o['name']} y_range_m"),
                yaw_range_rad=_range(p["yaw_range_rad"], f"{where}: object {o['name']} yaw_range_rad"),
                reference_pos_m=tuple(float(v) for v in p["reference_pos_m"]),  # type: ignore[arg-type]
                z_offset_m=float(p["z_offset_m"]),
                bottom_offset_z_m=float(p["bottom_offset_z_m"]),
                top_offset_z_m=float(p["top_offset_z_m"]),
                horizontal_radius_m=float(p["horizontal_radius_m"]),
                rest_z_m=None if p.get("rest_z_m") is None else float(p["rest_z_m"]),
            )
            objects.append(
                ObjectSpec(name=str(o["name"]), body=str(o["body"]), joint=str(o["joint"]), placement=placement,
                           grasp_offset_m=float(o.get("grasp_offset_m", 0.0)))
            )
        keypoints = tuple(
            KeypointSpec(name=str(k["name"]), body=str(k["body"]), site=None if k.get("site") is None else str(k["site"]),
                         offset_m=tuple(float(v) for v in k.get("offset_m", (0.0, 0.0, 0.0))),  # type: ignore[arg-type]
                         plane_z_m=None if k.get("plane_z_m") is None else float(k["plane_z_m"]),
                         visibility_window_px=int(k.get("visibility_window_px", 1)),
                         symmetry_order=int(k.get("symmetry_order", 1)),
                         below_surface_m=float(k.get("below_surface_m", 0.0)))
            for k in require(raw, "keypoints", where)
        )
        subtasks = tuple(
            SubtaskSpec(name=str(s["name"]), primitive=str(s["primitive"]), object=str(s["object"]),
                        keypoints=tuple(str(k) for k in s["keypoints"]),
                        park_after=None if s.get("park_after") is None else bool(s["park_after"]),
                        target_offset_m=tuple(float(v) for v in s.get("target_offset_m", (0.0, 0.0, 0.0))))  # type: ignore[arg-type]
            for s in require(raw, "subtasks", where)
        )
        success = success_rule_from_dict(require(raw, "success", where), where)
        fixtures = []
        for f in raw.get("fixtures", ()):
            fw = f"{where}: fixture {f['name']}"
            fixtures.append(FixtureSpec(
                name=str(f["name"]), body=str(f["body"]),
                x_range_m=_range(f["x_range_m"], f"{fw} x_range_m"), y_range_m=_range(f["y_range_m"], f"{fw} y_range_m"),
                yaw_range_rad=_range(f.get("yaw_range_rad", (0.0, 0.0)), f"{fw} yaw_range_rad"),
                reference_xy_m=tuple(float(v) for v in f.get("reference_xy_m", (0.0, 0.0)))[:2],  # type: ignore[arg-type]
                horizontal_radius_m=float(f.get("horizontal_radius_m", 0.0))))
        t = require(raw, "table", where)
        return Task(
            name=str(require(raw, "name", where)),
            description=str(raw.get("description", "")),
            robot=robot,
            camera=camera,
            table_body=str(t["body"]),
            table_top_z_m=float(t["top_z_m"]),
            objects=tuple(objects),
            keypoints=keypoints,
            subtasks=subtasks,
            success=success,
            time_limit_s=float(raw.get("time_limit_s", 60.0)),
            source=source,
            fixtures=tuple(fixtures),
            min_fixture_distance_m=float(raw.get("min_fixture_distance_m", 0.0)),
        )
    except InvalidTask as exc:
        if str(exc).startswith(where):
            raise
        raise InvalidTask(f"{where}: {exc}") from None
    except (KeyError, TypeError, ValueError, AttributeError, OverflowError) as exc:
        raise InvalidTask(f"{where}: malformed task data ({type(exc).__name__}: {exc})") from None


def _heightmap(raw: Any, where: str) -> HeightmapSpec | None:
    if raw is None:
        return None
    try:
        return HeightmapSpec(x_range_m=tuple(raw["x_range_m"]), y_range_m=tuple(raw["y_range_m"]),
                             cell_m=raw["cell_m"], floor_z_m=raw["floor_z_m"],
                             max_height_m=raw.get("max_height_m", 0.3), ceiling_m=raw.get("ceiling_m"),
                             max_depth_step_m=raw.get("max_depth_step_m"))
    except HeightmapError as exc:
        raise InvalidTask(f"{where}: {exc}") from None


def _robot(raw: Any, where: str) -> RobotConfig:
    """The robot block as controllers' :class:`~controllers.RobotConfig` (its own checks, as InvalidTask)."""
    from controllers import InvalidConfig, RobotConfig

    if not isinstance(raw, dict):
        raise InvalidTask(f"{where}: 'robot' must be an object, got {type(raw).__name__}")
    try:
        return RobotConfig.from_mapping(raw)
    except InvalidConfig as exc:
        raise InvalidTask(f"{where}: robot: {exc}") from None


def task_path_for(scene_path: Path) -> Path:
    """``scenes/foo.xml`` -> ``scenes/foo.task.json``."""
    return scene_path.with_suffix(".task.json")


class _NonFiniteNumber(ValueError):
    pass


def _finite_float(text: str) -> float:
    value = float(text)
    if not math.isfinite(value):
        raise _NonFiniteNumber(text)
    return value


def _no_constant(text: str) -> float:
    raise _NonFiniteNumber(text)


def parse_task_json(text: bytes | str, where: str) -> Any:
    """JSON of a task file: UTF-8, and every number finite (NaN, Infinity and 1e999 are refused)."""
    try:
        if isinstance(text, bytes):
            text = text.decode("utf-8")
        return json.loads(text, parse_float=_finite_float, parse_constant=_no_constant)
    except UnicodeDecodeError:
        raise InvalidTask(f"{where}: not a text file (not UTF-8)") from None
    except _NonFiniteNumber as exc:
        raise InvalidTask(f"{where}: the number {exc} is not finite; every number in a task must be") from None
    except json.JSONDecodeError as exc:
        raise InvalidTask(f"{where}: not valid JSON (line {exc.lineno}: {exc.msg})") from None
    except RecursionError:
        raise InvalidTask(f"{where}: JSON nested too deeply") from None


def load_task(path: str | Path) -> Task:
    path = Path(path)
    if not path.is_file():
        raise SceneNotFound(f"task file {path} does not exist (every scene needs a <scene>.task.json beside it)")
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise InvalidTask(f"{path}: cannot read the task file ({exc.strerror or exc})") from None
    return _parse(parse_task_json(data, str(path)), path)


def task_from_dict(raw: dict[str, Any]) -> Task:
    return _parse(raw, None)
