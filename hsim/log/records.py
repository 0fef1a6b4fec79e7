"""What a log reads back as: one typed record per message (images, depth, calibration, transforms, joint states,
decisions, labels, events, the outcome) and :class:`EpisodeLog`, a whole episode's records by kind.

:mod:`hsim.log.reader` makes them from an MCAP file; times are simulation time in seconds.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import NamedTuple, Union

import cv2
import numpy as np

from hsim.errors import McapReadError
from hsim.log.messages import (
    TOPIC_DECISION,
    TOPIC_EPISODE,
    TOPIC_EVENT,
    TOPIC_LABEL,
    TOPIC_WRIST,
    DecisionMessage,
    EpisodeMessage,
    EventKind,
    EventMessage,
    LabelMessage,
    WristMessage,
)


def decode_image(data: bytes) -> np.ndarray:
    """PNG / JPEG bytes -> (H, W, 3) uint8 RGB."""
    bgr = cv2.imdecode(np.frombuffer(data, dtype=np.uint8), cv2.IMREAD_COLOR)
    if bgr is None:
        raise McapReadError("an image in the log could not be decoded (corrupt PNG/JPEG data)")
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)



class Pose(NamedTuple):
    """A world pose: ``pos_m`` (3,) float64 metres, ``quat_wxyz`` (4,) float64 (w, x, y, z)."""

    pos_m: np.ndarray
    quat_wxyz: np.ndarray

    def matrix(self) -> np.ndarray:
        """(4, 4) T_world_child."""
        w, x, y, z = self.quat_wxyz / np.linalg.norm(self.quat_wxyz)
        T = np.eye(4)
        T[:3, :3] = [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
        T[:3, 3] = self.pos_m
        return T


@dataclass(frozen=True)
class ImageRecord:
    """A camera frame (``/camera/<camera>/image``) or decision overlay (``.../overlay``).

    Attributes:
        t_s: simulation time, seconds.
        camera: camera name (the frame id).
        kind: ``"image"`` or ``"overlay"``.
        format: ``"png"`` or ``"jpeg"``.
        data: the compressed bytes as logged.
        rgb: (H, W, 3) uint8 RGB, or None when read with ``decode_images=False``
            (then :meth:`decode` gives it).
    """

    t_s: float
    camera: str
    kind: str
    format: str
    data: bytes = field(repr=False)
    rgb: np.ndarray | None = field(default=None, repr=False)

    def decode(self) -> np.ndarray:
        return self.rgb if self.rgb is not None else decode_image(self.data)


@dataclass(frozen=True)
class DepthRecord:
    """``/camera/<camera>/depth``: ``depth_m`` (H, W) float32, z in the camera frame, metres."""

    t_s: float
    camera: str
    depth_m: np.ndarray = field(repr=False)


@dataclass(frozen=True)
class CalibrationRecord:
    """``/camera/<camera>/calibration``.

    Attributes:
        K: (3, 3) float64 intrinsics, pixels.
        width, height: image size, pixels.
        T_world_cam: (4, 4) camera pose (OpenCV camera frame) from the ``/tf`` entry
            ``world -> <camera>`` logged with it, or None if the log has none.
    """

    t_s: float
    camera: str
    K: np.ndarray
    width: int
    height: int
    T_world_cam: np.ndarray | None = None


@dataclass(frozen=True)
class TransformsRecord:
    """One ``/tf`` message: child frame id -> world pose (parent frame ``world``)."""

    t_s: float
    poses: dict[str, Pose]


@dataclass(frozen=True)
class JointStatesRecord:
    """One ``/joint_states`` message; (N,) float64 arrays, NaN where a value was not logged."""

    t_s: float
    names: list[str]
    position: np.ndarray
    velocity: np.ndarray
    effort: np.ndarray


@dataclass(frozen=True)
class DecisionRecord:
    """One ``/hsim/decision`` at ``t_s``."""

    t_s: float
    message: DecisionMessage


@dataclass(frozen=True)
class LabelRecord:
    """One ``/hsim/label`` (demonstrations) at ``t_s``."""

    t_s: float
    message: LabelMessage


@dataclass(frozen=True)
class EventRecord:
    """One ``/hsim/event`` at ``t_s``."""

    t_s: float
    message: EventMessage

    @property
    def kind(self) -> EventKind:
        return self.message.kind


@dataclass(frozen=True)
class WristRecord:
    """One ``/hsim/wrist`` at ``t_s``."""

    t_s: float
    message: WristMessage


@dataclass(frozen=True)
class EpisodeRecord:
    """The ``/hsim/episode`` outcome message at ``t_s``."""

    t_s: float
    message: EpisodeMessage


Record = Union[ImageRecord, DepthRecord, CalibrationRecord, TransformsRecord, JointStatesRecord,
               DecisionRecord, EventRecord, EpisodeRecord, LabelRecord, WristRecord]


_RECORD_OF_TOPIC: dict[str, type] = {TOPIC_DECISION: DecisionRecord, TOPIC_EVENT: EventRecord,
                                     TOPIC_EPISODE: EpisodeRecord, TOPIC_LABEL: LabelRecord, TOPIC_WRIST: WristRecord}


@dataclass
class TopicStats:
    """Per-topic summary: schema name, message count, first/last log time (s)."""

    topic: str
    schema: str
    count: int = 0
    first_t_s: float = float("nan")
    last_t_s: float = float("nan")

    @property
    def rate_hz(self) -> float:
        """Mean rate over the topic's own span; 0 with fewer than two messages."""
        span = self.last_t_s - self.first_t_s
        return (self.count - 1) / span if self.count > 1 and span > 0 else 0.0


@dataclass
class EpisodeLog:
    """Everything read from one episode file, each list in log-time order."""

    path: Path
    topics: dict[str, TopicStats] = field(default_factory=dict)
    images: list[ImageRecord] = field(default_factory=list)
    overlays: list[ImageRecord] = field(default_factory=list)
    depths: list[DepthRecord] = field(default_factory=list)
    calibrations: list[CalibrationRecord] = field(default_factory=list)
    transforms: list[TransformsRecord] = field(default_factory=list)
    joint_states: list[JointStatesRecord] = field(default_factory=list)
    decisions: list[DecisionRecord] = field(default_factory=list)
    events: list[EventRecord] = field(default_factory=list)
    labels: list[LabelRecord] = field(default_factory=list)
    wrist: list[WristRecord] = field(default_factory=list)
    outcome: EpisodeMessage | None = None
    truncated: bool = False
    message_count: int = 0

    @property
    def cameras(self) -> list[str]:
        return sorted({r.camera for r in [*self.images, *self.overlays, *self.depths, *self.calibrations]})

    @property
    def start_t_s(self) -> float:
        firsts = [s.first_t_s for s in self.topics.values() if s.count]
        return min(firsts) if firsts else 0.0

    @property
    def end_t_s(self) -> float:
        lasts = [s.last_t_s for s in self.topics.values() if s.count]
        return max(lasts) if lasts else 0.0

    @property
    def duration_s(self) -> float:
        return self.end_t_s - self.start_t_s

    def final_poses(self) -> dict[str, Pose]:
        """The latest logged world pose of every ``/tf`` child frame."""
        out: dict[str, Pose] = {}
        for rec in self.transforms:
            out.update(rec.poses)
        return out

    def add(self, rec: Record) -> None:
        if isinstance(rec, ImageRecord):
            (self.images if rec.kind == "image" else self.overlays).append(rec)
        elif isinstance(rec, DepthRecord):
            self.depths.append(rec)
        elif isinstance(rec, CalibrationRecord):
            self.calibrations.append(rec)
        elif isinstance(rec, TransformsRecord):
            self.transforms.append(rec)
        elif isinstance(rec, JointStatesRecord):
            self.joint_states.append(rec)
        elif isinstance(rec, DecisionRecord):
            self.decisions.append(rec)
        elif isinstance(rec, EventRecord):
            self.events.append(rec)
        elif isinstance(rec, LabelRecord):
            self.labels.append(rec)
        elif isinstance(rec, WristRecord):
            self.wrist.append(rec)
        elif isinstance(rec, EpisodeRecord):
            self.outcome = rec.message


__all__ = ["CalibrationRecord", "DecisionRecord", "DepthRecord", "EpisodeLog", "EpisodeRecord", "EventRecord",
           "ImageRecord", "JointStatesRecord", "LabelRecord", "Pose", "Record", "TopicStats", "TransformsRecord",
           "WristRecord", "decode_image"]
