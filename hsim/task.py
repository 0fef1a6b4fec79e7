"""Task specifications: the data next to a scene that says what to do in it.

A task file (``scenes/<scene>.task.json``) names the robot's joints and
actuators, the perception camera, the objects and their randomised placement
(robosuite's ranges), the keypoints perception predicts, the ordered sub-tasks
and the success rule. Nothing in the runner is specific to one task: a second
scene only needs a second task file.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from hsim.errors import InvalidTask, SceneNotFound

PRIMITIVES = ("pick", "place")


def _require(d: dict[str, Any], key: str, where: str) -> Any:
    if key not in d:
        raise InvalidTask(f"{where}: missing field {key!r}")
    return d[key]


def _range(values: Any, where: str) -> tuple[float, float]:
    lo, hi = (float(v) for v in values)
    if not lo <= hi:
        raise InvalidTask(f"{where}: range [{lo}, {hi}] has min > max")
    return lo, hi


@dataclass(frozen=True)
class RobotSpec:
    arm_joints: tuple[str, ...]
    arm_actuators: tuple[str, ...]
    gripper_joints: tuple[str, ...]
    gripper_actuators: tuple[str, ...]
    finger_bodies: tuple[str, ...]
    grip_site: str
    base_body: str
    init_qpos: tuple[float, ...]

    def __post_init__(self) -> None:
        if len(self.arm_joints) != len(self.arm_actuators):
            raise InvalidTask(f"robot: {len(self.arm_joints)} arm joints but {len(self.arm_actuators)} arm actuators")
        if len(self.init_qpos) != len(self.arm_joints):
            raise InvalidTask(f"robot: init_qpos has {len(self.init_qpos)} values for {len(self.arm_joints)} joints")


@dataclass(frozen=True)
class CameraSpec:
    """Which MJCF camera perception uses, and at what resolution (pixels)."""

    name: str
    width: int
    height: int

    def __post_init__(self) -> None:
        if self.width <= 0 or self.height <= 0 or self.width % 8 or self.height % 8:
            raise InvalidTask(f"camera {self.name!r}: resolution {self.width}x{self.height} must be positive multiples of 8")


@dataclass(frozen=True)
class PlacementSpec:
    """robosuite's UniformRandomSampler for one object (metres, radians, world frame)."""

    x_range_m: tuple[float, float]
    y_range_m: tuple[float, float]
    yaw_range_rad: tuple[float, float]
    reference_pos_m: tuple[float, float, float]
    z_offset_m: float
    bottom_offset_z_m: float
    top_offset_z_m: float
    horizontal_radius_m: float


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
    name: str
    primitive: str
    object: str
    keypoints: tuple[str, ...]

    def __post_init__(self) -> None:
        if self.primitive not in PRIMITIVES:
            raise InvalidTask(f"sub-task {self.name!r}: primitive {self.primitive!r} is not one of {PRIMITIVES}")
        if not self.keypoints:
            raise InvalidTask(f"sub-task {self.name!r}: names no keypoints")


@dataclass(frozen=True)
class SuccessSpec:
    """robosuite's rule: object within ``xy_tolerance_m`` of its target body in x and y, lower
    than table top + ``max_height_above_table_m``, and the gripper clear:
    ``1 - tanh(reach_scale_per_m * d) < max_reach_reward``."""

    rule: str
    pairs: tuple[tuple[str, str], ...]
    xy_tolerance_m: float
    max_height_above_table_m: float
    reach_scale_per_m: float
    max_reach_reward: float

    def __post_init__(self) -> None:
        if self.rule != "robosuite_objects_on_pegs":
            raise InvalidTask(f"success: unknown rule {self.rule!r} (known: 'robosuite_objects_on_pegs')")

    @property
    def min_gripper_clearance_m(self) -> float:
        """The gripper-object distance above which the reach term is below its limit."""
        return math.atanh(1.0 - self.max_reach_reward) / self.reach_scale_per_m


@dataclass(frozen=True)
class Task:
    name: str
    description: str
    robot: RobotSpec
    camera: CameraSpec
    table_body: str
    table_top_z_m: float
    objects: tuple[ObjectSpec, ...]
    keypoints: tuple[KeypointSpec, ...]
    subtasks: tuple[SubtaskSpec, ...]
    success: SuccessSpec
    time_limit_s: float
    source: Path | None = field(default=None, compare=False)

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
        for obj, _target in self.success.pairs:
            if obj not in obj_names:
                raise InvalidTask(f"success: object {obj!r} is not among the objects {sorted(obj_names)}")
        if self.time_limit_s <= 0:
            raise InvalidTask(f"time_limit_s must be positive, got {self.time_limit_s}")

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

    def body_names(self) -> list[str]:
        """Every MJCF body the task refers to (checked against the scene at load)."""
        names = [self.table_body, self.robot.base_body, *self.robot.finger_bodies]
        names += [o.body for o in self.objects]
        names += [k.body for k in self.keypoints]
        names += [t for _o, t in self.success.pairs]
        return list(dict.fromkeys(names))


def _parse(raw: dict[str, Any], source: Path | None) -> Task:
    where = str(source) if source else "task"
    try:
        r = _require(raw, "robot", where)
        robot = RobotSpec(
            arm_joints=tuple(r["arm_joints"]),
            arm_actuators=tuple(r["arm_actuators"]),
            gripper_joints=tuple(r["gripper_joints"]),
            gripper_actuators=tuple(r["gripper_actuators"]),
            finger_bodies=tuple(r["finger_bodies"]),
            grip_site=str(r["grip_site"]),
            base_body=str(r["base_body"]),
            init_qpos=tuple(float(q) for q in r["init_qpos"]),
        )
        c = _require(raw, "camera", where)
        camera = CameraSpec(name=str(c["name"]), width=int(c["width"]), height=int(c["height"]))
        objects = []
        for o in _require(raw, "objects", where):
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
            )
            objects.append(
                ObjectSpec(name=str(o["name"]), body=str(o["body"]), joint=str(o["joint"]), placement=placement,
                           grasp_offset_m=float(o.get("grasp_offset_m", 0.0)))
            )
        keypoints = tuple(
            KeypointSpec(name=str(k["name"]), body=str(k["body"]), site=k.get("site"),
                         offset_m=tuple(float(v) for v in k.get("offset_m", (0.0, 0.0, 0.0))),  # type: ignore[arg-type]
                         plane_z_m=None if k.get("plane_z_m") is None else float(k["plane_z_m"]),
                         visibility_window_px=int(k.get("visibility_window_px", 1)),
                         below_surface_m=float(k.get("below_surface_m", 0.0)))
            for k in _require(raw, "keypoints", where)
        )
        subtasks = tuple(
            SubtaskSpec(name=str(s["name"]), primitive=str(s["primitive"]), object=str(s["object"]),
                        keypoints=tuple(s["keypoints"]))
            for s in _require(raw, "subtasks", where)
        )
        s = _require(raw, "success", where)
        success = SuccessSpec(
            rule=str(s["rule"]),
            pairs=tuple((str(p["object"]), str(p["target_body"])) for p in s["pairs"]),
            xy_tolerance_m=float(s["xy_tolerance_m"]),
            max_height_above_table_m=float(s["max_height_above_table_m"]),
            reach_scale_per_m=float(s["reach_scale_per_m"]),
            max_reach_reward=float(s["max_reach_reward"]),
        )
        t = _require(raw, "table", where)
        return Task(
            name=str(_require(raw, "name", where)),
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
        )
    except InvalidTask:
        raise
    except (KeyError, TypeError, ValueError) as exc:
        raise InvalidTask(f"{where}: malformed task data ({type(exc).__name__}: {exc})") from None


def task_path_for(scene_path: Path) -> Path:
    """``scenes/foo.xml`` -> ``scenes/foo.task.json``."""
    return scene_path.with_suffix(".task.json")


def load_task(path: str | Path) -> Task:
    path = Path(path)
    if not path.is_file():
        raise SceneNotFound(f"task file {path} does not exist (every scene needs a <scene>.task.json beside it)")
    try:
        raw = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise InvalidTask(f"{path}: not valid JSON (line {exc.lineno}: {exc.msg})") from None
    return _parse(raw, path)


def task_from_dict(raw: dict[str, Any]) -> Task:
    return _parse(raw, None)


# -- success -----------------------------------------------------------------


def objects_on_targets(
    task: Task,
    object_pos_world: dict[str, np.ndarray],
    target_pos_world: dict[str, np.ndarray],
    grip_pos_world: np.ndarray,
) -> dict[str, bool]:
    """robosuite's success rule per object (pure function of world positions, metres).

    Args:
        object_pos_world: object name -> (3,) body position.
        target_pos_world: target body name -> (3,) body position.
        grip_pos_world: (3,) position of the gripper's grip site.
    Returns:
        object name -> whether it is on its target with the gripper clear.
    """
    s = task.success
    out: dict[str, bool] = {}
    for obj, target in s.pairs:
        p = np.asarray(object_pos_world[obj], dtype=float)
        t = np.asarray(target_pos_world[target], dtype=float)
        on = (
            abs(p[0] - t[0]) < s.xy_tolerance_m
            and abs(p[1] - t[1]) < s.xy_tolerance_m
            and p[2] < task.table_top_z_m + s.max_height_above_table_m
        )
        reach = 1.0 - math.tanh(s.reach_scale_per_m * float(np.linalg.norm(np.asarray(grip_pos_world) - p)))
        out[obj] = bool(on and reach < s.max_reach_reward)
    return out
