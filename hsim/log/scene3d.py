"""The 3D scene topic: plain drawings of the loop -> Foxglove's ``foxglove.SceneUpdate``.

``/hsim/scene`` (``foxglove.SceneUpdate``, protobuf) shows in Foxglove's 3D panel
what the loop thought and planned, in the frames of ``/tf``:

============================  ==============  ===========================================================
entity id                     frame           what
============================  ==============  ===========================================================
``static/<body>``             ``world`` or    the table (world) and each target body (a peg, in its own
                              the body's      ``/tf`` frame, frame-locked), from the model's geoms
``targets``                   ``world``       the back-projected keypoints of the latest decision (spheres
                                              with their names)
``path/<n>``                  ``world``       the planned grip-site path of primitive n: its start and its
                                              IK waypoints, in order
``grasp``                     ``world``       the grasp pose of the latest pick (axes: x red, y green, z blue)
============================  ==============  ===========================================================

A :class:`Drawing` is plain data (numpy arrays and strings), so it pickles to the
log writer process; :func:`scene_update` makes the Foxglove message from it. An
entity replaces any earlier one of the same id (Foxglove's rule), so ``targets``
and ``grasp`` always show the latest.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from foxglove.messages import (
    ArrowPrimitive,
    Color,
    CubePrimitive,
    CylinderPrimitive,
    KeyValuePair,
    LinePrimitive,
    LinePrimitiveLineType,
    Point3,
    Pose,
    Quaternion,
    SceneEntity,
    SceneUpdate,
    SpherePrimitive,
    TextPrimitive,
    Timestamp,
    Vector3,
)

TOPIC_SCENE = "/hsim/scene"
SHAPE_KINDS = ("cube", "sphere", "cylinder")


@dataclass(frozen=True)
class Shape:
    """A solid: ``kind`` one of cube / sphere / cylinder (axis z), centred at ``pos_m`` (3,) in the
    drawing's frame, rotated by ``quat_wxyz`` (4,), full extents ``size_m`` (3,) metres, ``rgba`` in [0, 1]."""

    kind: str
    pos_m: np.ndarray
    quat_wxyz: np.ndarray
    size_m: np.ndarray
    rgba: tuple[float, float, float, float]

    def __post_init__(self) -> None:
        if self.kind not in SHAPE_KINDS:
            raise ValueError(f"shape kind must be one of {SHAPE_KINDS}, got {self.kind!r}")


@dataclass(frozen=True)
class Polyline:
    """Points (N, 3) metres in the drawing's frame joined in order; ``thickness_px`` on screen."""

    points_m: np.ndarray
    rgba: tuple[float, float, float, float]
    thickness_px: float = 3.0


@dataclass(frozen=True)
class Axes:
    """A pose as three arrows (x red, y green, z blue) of ``length_m`` at ``pos_m`` (3,), rotated by ``quat_wxyz``."""

    pos_m: np.ndarray
    quat_wxyz: np.ndarray
    length_m: float = 0.06


@dataclass(frozen=True)
class Label:
    """Text at ``pos_m`` (3,), facing the viewer."""

    pos_m: np.ndarray
    text: str
    rgba: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0)


@dataclass(frozen=True)
class Drawing:
    """One scene entity: an id (a later drawing of the same id replaces it) in frame ``frame_id`` of ``/tf``.

    Attributes:
        frame_locked: follow ``frame_id`` as ``/tf`` moves it (a body's own frame), else stay where drawn.
    """

    entity_id: str
    frame_id: str
    shapes: tuple[Shape, ...] = ()
    lines: tuple[Polyline, ...] = ()
    axes: tuple[Axes, ...] = ()
    labels: tuple[Label, ...] = ()
    frame_locked: bool = False
    metadata: dict[str, str] = field(default_factory=dict)


# -- to Foxglove's messages -----------------------------------------------------------


def _vec(p: np.ndarray) -> Vector3:
    p = np.asarray(p, dtype=np.float64).reshape(3)
    return Vector3(x=float(p[0]), y=float(p[1]), z=float(p[2]))


def _pose(pos_m: np.ndarray, quat_wxyz: np.ndarray) -> Pose:
    q = np.asarray(quat_wxyz, dtype=np.float64).reshape(4)
    return Pose(position=_vec(pos_m), orientation=Quaternion(x=float(q[1]), y=float(q[2]), z=float(q[3]), w=float(q[0])))


def _colour(rgba: Sequence[float]) -> Color:
    r, g, b, a = (float(c) for c in rgba)
    return Color(r=r, g=g, b=b, a=a)


def quat_wxyz_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(4,) Hamilton product a * b of (w, x, y, z) quaternions."""
    w1, x1, y1, z1 = a
    w2, x2, y2, z2 = b
    return np.array([w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2, w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
                     w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2, w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2])


# an arrow points along its pose's +x: these turn +x onto y and z
_X_TO_AXIS = {
    "x": (np.array([1.0, 0.0, 0.0, 0.0]), (1.0, 0.2, 0.2, 1.0)),
    "y": (np.array([np.sqrt(0.5), 0.0, 0.0, np.sqrt(0.5)]), (0.2, 1.0, 0.2, 1.0)),
    "z": (np.array([np.sqrt(0.5), 0.0, -np.sqrt(0.5), 0.0]), (0.3, 0.5, 1.0, 1.0)),
}


def scene_entity(t_ns: int, d: Drawing) -> SceneEntity:
    """The :class:`foxglove.messages.SceneEntity` of a drawing, stamped ``t_ns`` (lifetime: until replaced)."""
    stamp = Timestamp(t_ns // 1_000_000_000, t_ns % 1_000_000_000)
    cubes, spheres, cylinders = [], [], []
    for s in d.shapes:
        pose, size, colour = _pose(s.pos_m, s.quat_wxyz), _vec(s.size_m), _colour(s.rgba)
        if s.kind == "cube":
            cubes.append(CubePrimitive(pose=pose, size=size, color=colour))
        elif s.kind == "sphere":
            spheres.append(SpherePrimitive(pose=pose, size=size, color=colour))
        else:
            cylinders.append(CylinderPrimitive(pose=pose, size=size, bottom_scale=1.0, top_scale=1.0, color=colour))
    lines = [LinePrimitive(type=LinePrimitiveLineType.LineStrip, pose=_pose(np.zeros(3), np.array([1.0, 0, 0, 0])),
                           thickness=float(ln.thickness_px), scale_invariant=True,
                           points=[Point3(x=float(p[0]), y=float(p[1]), z=float(p[2]))
                                   for p in np.asarray(ln.points_m, dtype=np.float64).reshape(-1, 3)],
                           color=_colour(ln.rgba))
             for ln in d.lines]
    arrows = []
    for ax in d.axes:
        q = np.asarray(ax.quat_wxyz, dtype=np.float64)
        for turn, rgba in _X_TO_AXIS.values():
            arrows.append(ArrowPrimitive(pose=_pose(ax.pos_m, quat_wxyz_mul(q, turn)), shaft_length=0.8 * ax.length_m,
                                         shaft_diameter=0.1 * ax.length_m, head_length=0.2 * ax.length_m,
                                         head_diameter=0.2 * ax.length_m, color=_colour(rgba)))
    texts = [TextPrimitive(pose=_pose(lb.pos_m, np.array([1.0, 0, 0, 0])), billboard=True, font_size=12.0,
                           scale_invariant=True, color=_colour(lb.rgba), text=lb.text) for lb in d.labels]
    return SceneEntity(timestamp=stamp, frame_id=d.frame_id, id=d.entity_id, frame_locked=d.frame_locked,
                       metadata=[KeyValuePair(key=k, value=v) for k, v in d.metadata.items()],
                       cubes=cubes, spheres=spheres, cylinders=cylinders, lines=lines, arrows=arrows, texts=texts)


def scene_update(t_ns: int, drawings: Sequence[Drawing]) -> SceneUpdate:
    """One ``foxglove.SceneUpdate`` adding (or replacing) the entities of ``drawings``."""
    return SceneUpdate(entities=[scene_entity(t_ns, d) for d in drawings])
