"""The episode logger: one MCAP file per episode, timestamped in simulation time.

:class:`EpisodeLogger` writes ``DIR/episode_<seed>.mcap`` through foxglove-sdk: Foxglove's well-known
schemas where one exists (images, depth, calibration, ``/tf``, ``/joint_states``, the 3D scene), JSON with a
JSON schema generated from :mod:`hsim.log.messages` for hsim's own messages (decision, event, label, and
``/hsim/episode``, the outcome, always the last). The topics and what each holds: ``docs/episode_log.md``.
Every timestamp is simulation time, ``round(t_s * 1e9)`` ns.

Crash safety: the file is written in place and flushed every ``LogRates.flush_period_s`` of simulation
time and after every decision, so a hard kill loses at most that much (:func:`hsim.log.reader.read_episode`
reads such a file as truncated); an exception escaping a ``with EpisodeLogger(...)`` block writes a final
``/hsim/episode`` that says ``interrupted`` or ``failure`` and closes the file properly. A failed write (a
full disk above all) is raised once, by the logging call that met it, as :class:`~hsim.errors.DiskFull` or
:class:`~hsim.errors.OutputError`; nothing more is written and ``close`` closes quietly. Each logger owns a
private ``foxglove.Context``: two loggers never see each other's channels.

Stops: every call into foxglove-sdk's writer (a message, a flush, the close) holds SIGINT and SIGTERM back
for its moment (:func:`hsim.signals.stops_held`). The writer is Rust that writes through
:class:`~hsim.log.logfile.LogFile`'s Python ``write``; a stop raised there came back as the writer's own
``error logging message: McapError(...)`` on stderr, beside the run's one line, and the message was lost. A
held stop is raised right after the call, between two messages.
"""

from __future__ import annotations

import json
import math
import platform
import time
from dataclasses import dataclass
from importlib import metadata as _metadata
from pathlib import Path
from types import TracebackType
from typing import Any, Mapping, Sequence

import foxglove
import mujoco
import numpy as np
from foxglove.channels import (
    CameraCalibrationChannel,
    CompressedImageChannel,
    FrameTransformsChannel,
    ImageAnnotationsChannel,
    JointStatesChannel,
    RawImageChannel,
    SceneUpdateChannel,
)
from foxglove.mcap import MCAPCompression, MCAPWriteOptions
from foxglove.messages import (
    CameraCalibration,
    CircleAnnotation,
    Color,
    CompressedImage,
    FrameTransform,
    FrameTransforms,
    JointState,
    JointStates,
    ImageAnnotations,
    Point2,
    Quaternion,
    RawImage,
    TextAnnotation,
    Timestamp,
    Vector3,
)

from hsim.errors import HsimError, InvalidConfig
from hsim.failures import Failure, FailureKind, Outcome, interrupted_outcome
from hsim.log.images import ImageEncoding, encode_rgb
from hsim.log.logfile import LogFile, quiet_failed_writes
from hsim.log.messages import (
    EPISODE_SCHEMA_VERSION,
    MESSAGE_OF_TOPIC,
    TOPIC_DECISION,
    TOPIC_EPISODE,
    TOPIC_EVENT,
    TOPIC_LABEL,
    TOPIC_WRIST,
    DecisionMessage,
    EpisodeMessage,
    EventMessage,
    WristMessage,
    LabelMessage,
)
from hsim.log.scene3d import TOPIC_SCENE, Drawing, scene_update
from hsim.outputs import write_error
from hsim.schema import json_schema, to_jsonable
from hsim.signals import stops_held

WORLD_FRAME = "world"
TOPIC_TF = "/tf"
TOPIC_JOINT_STATES = "/joint_states"
_EPS_S = 1e-9


def camera_topic(camera: str, kind: str) -> str:
    """``/camera/<camera>/<kind>``, kind one of image, depth, calibration, overlay, keypoints."""
    return f"/camera/{camera}/{kind}"


def episode_path(out_dir: str | Path, seed: int) -> Path:
    """Where the episode of ``seed`` is logged: ``out_dir/episode_<seed>.mcap``."""
    return Path(out_dir) / f"episode_{seed}.mcap"


# -- config ------------------------------------------------------------------------


@dataclass(frozen=True)
class LogRates:
    """How often the logger wants the periodic streams, in simulation time.

    Attributes:
        image_rate_hz: camera image stream (decision frames are logged in addition); > 0.
        state_rate_hz: ``/tf`` and ``/joint_states``; > 0 (the contract asks >= 50 Hz).
        flush_period_s: sim-time period between chunk flushes to disk (what a hard kill
            can lose at most); > 0.
    """

    image_rate_hz: float = 4.0
    state_rate_hz: float = 50.0
    flush_period_s: float = 1.0

    def __post_init__(self) -> None:
        for name in ("image_rate_hz", "state_rate_hz", "flush_period_s"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise InvalidConfig(f"LogRates.{name} must be a positive finite number, got {value!r}")


# -- small pure helpers ------------------------------------------------------------


def seconds_to_ns(t_s: float) -> int:
    """Simulation time in seconds -> integer nanoseconds (MCAP log time)."""
    if not math.isfinite(t_s) or t_s < 0:
        raise ValueError(f"simulation time must be finite and >= 0, got {t_s!r}")
    return int(round(t_s * 1e9))


def next_on_grid(t_s: float, rate_hz: float) -> float:
    """The next slot of a ``rate_hz`` grid strictly after ``t_s``: no drift, no bursts."""
    return (math.floor(t_s * rate_hz + 1e-6) + 1) / rate_hz


def is_due(t_s: float, next_t_s: float) -> bool:
    """Whether a stream scheduled for ``next_t_s`` wants a message at ``t_s`` (1 ns tolerance)."""
    return t_s + _EPS_S >= next_t_s


def _stamp(t_ns: int) -> Timestamp:
    return Timestamp(t_ns // 1_000_000_000, t_ns % 1_000_000_000)


def quat_wxyz_from_matrix(R: np.ndarray) -> np.ndarray:
    """(4,) unit quaternion (w, x, y, z) of a (3, 3) rotation matrix."""
    q = np.empty(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(R, dtype=np.float64).reshape(9))
    return q


def package_versions() -> dict[str, str]:
    """Versions of the packages that shape an episode (and Python's)."""
    versions = {"python": platform.python_version()}
    for dist in ("hsim", "mujoco", "foxglove-sdk", "mcap", "numpy", "mink", "ruckig", "robosuite", "torch"):
        try:
            versions[dist] = _metadata.version(dist)
        except _metadata.PackageNotFoundError:
            continue
    return versions


# -- the logger --------------------------------------------------------------------


class EpisodeLogger:
    """Writes one episode to ``out_dir/episode_<seed>.mcap``.

    Use as a context manager. Every ``log_*`` call logs unconditionally; the
    ``due_*`` methods say whether a periodic stream wants a message at ``t_s``
    (so a runner can ask every control step and render only when due)::

        with EpisodeLogger(out_dir, seed, scene="scenes/nut_assembly.xml", perception="oracle") as log:
            log.log_calibration(0.0, cam.name, cam.K, cam.width_px, cam.height_px, cam.T_world_cam)
            while ...:
                if log.due_state(t_s):
                    log.log_transforms(t_s, poses)
                    log.log_joint_states(t_s, names, q, qd, tau)
                if log.due_image(t_s):
                    log.log_image(t_s, cam.name, renderer.rgb(data))
            log.close(Outcome(success=ok, failure=failure))

    Args:
        out_dir: folder of the run (created if missing).
        seed: the episode's seed; names the file.
        scene / perception / checkpoint / appearance: written into ``/hsim/episode`` (appearance: the
            episode's drawn scene randomisation, :meth:`hsim.world.randomize.AppearanceSample.as_dict`).
        rates: :class:`LogRates` (default 4 Hz images, 50 Hz state, 1 s flushes).
        encoding: how camera frames are compressed (:class:`~hsim.log.images.ImageEncoding`: PNG by default).

    A file of the same name is replaced (a re-run of the seed).
    """

    def __init__(
        self,
        out_dir: str | Path,
        seed: int,
        *,
        scene: str | Path = "",
        perception: str = "",
        checkpoint: str | Path | None = None,
        appearance: dict[str, Any] | None = None,
        rates: LogRates | None = None,
        encoding: ImageEncoding = ImageEncoding(),
    ) -> None:
        self.rates = rates if rates is not None else LogRates()
        self.seed = int(seed)
        self.scene = str(scene)
        self.perception = str(perception)
        self.checkpoint = None if checkpoint is None else str(checkpoint)
        self.appearance = appearance
        self.encoding = encoding
        self.path = episode_path(out_dir, self.seed)
        self.path.parent.mkdir(parents=True, exist_ok=True)

        self._ctx = foxglove.Context()
        options = MCAPWriteOptions(
            compression=MCAPCompression.Zstd,
            profile="",
            compression_threads=0,  # no compressor threads: the machine's cores belong to the physics
        )
        quiet_failed_writes()
        try:
            self._file = LogFile(self.path, overwrite=True)
        except OSError as exc:
            raise write_error(self.path, exc, "episode log") from None
        self._failure: HsimError | None = None  # the write error met, once raised to the caller
        try:
            self._writer = foxglove.open_mcap(self._file, context=self._ctx, writer_options=options)
        except Exception:
            self._file.close()
            if self._file.error is not None:
                raise write_error(self.path, self._file.error, "episode log") from None
            raise
        self._tf = FrameTransformsChannel(TOPIC_TF, context=self._ctx)
        self._joints = JointStatesChannel(TOPIC_JOINT_STATES, context=self._ctx)
        self._json_channels: dict[str, foxglove.Channel] = {}  # created on first use
        self._camera_channels: dict[str, Any] = {}
        self._scene: SceneUpdateChannel | None = None  # created on first use

        self._closed = False
        self._wall_start = time.perf_counter()
        self._last_t_ns = 0
        self._next_image_t_s = 0.0
        self._next_state_t_s = 0.0
        self._next_flush_t_s = self.rates.flush_period_s
        self.counts: dict[str, int] = {}

    # -- scheduling ------------------------------------------------------------------
    def due_image(self, t_s: float) -> bool:
        """True if the image stream wants a frame at ``t_s`` (cheap; call every step)."""
        return is_due(t_s, self._next_image_t_s)

    def due_state(self, t_s: float) -> bool:
        """True if ``/tf`` and ``/joint_states`` want a message at ``t_s``."""
        return is_due(t_s, self._next_state_t_s)

    # -- writing ---------------------------------------------------------------------
    def _check_open(self) -> None:
        if self._closed:
            raise RuntimeError(f"{self.path}: the episode logger is closed")
        if self._failure is not None:  # nothing more is written after a failed write
            raise type(self._failure)(str(self._failure))

    def _check_written(self) -> None:
        """Raise the write error foxglove-sdk's writer met (it logs rather than raises), once."""
        if self._file.error is not None and self._failure is None:
            self._failure = write_error(self.path, self._file.error, "episode log")
            raise type(self._failure)(str(self._failure)) from None

    def _emit(self, channel: Any, message: Any, t_ns: int) -> None:
        """Log ``message`` on ``channel``; a write that failed under it raises as DiskFull / OutputError."""
        try:
            with stops_held():  # (module docstring: a stop is never raised inside the writer's own code)
                channel.log(message, log_time=t_ns)
        except Exception:
            self._check_written()
            raise

    def _logged(self, topic: str, t_ns: int) -> None:
        self._check_written()
        self.counts[topic] = self.counts.get(topic, 0) + 1
        self._last_t_ns = max(self._last_t_ns, t_ns)
        if is_due(t_ns * 1e-9, self._next_flush_t_s):
            self.flush()
            self._next_flush_t_s = next_on_grid(t_ns * 1e-9, 1.0 / self.rates.flush_period_s)

    def flush(self) -> None:
        """Finish the current chunk and flush it to disk."""
        self._check_open()
        try:
            with stops_held():
                self._writer.flush()
        except Exception:
            self._check_written()
            raise
        self._check_written()

    def _camera(self, camera: str, kind: str) -> Any:
        key = camera_topic(camera, kind)
        ch = self._camera_channels.get(key)
        if ch is None:
            cls = {"image": CompressedImageChannel, "overlay": CompressedImageChannel,
                   "depth": RawImageChannel, "calibration": CameraCalibrationChannel,
                   "keypoints": ImageAnnotationsChannel}[kind]
            ch = self._camera_channels[key] = cls(key, context=self._ctx)
        return ch

    def _log_compressed(self, t_s: float, camera: str, kind: str, rgb: np.ndarray) -> None:
        self._check_open()
        t_ns = seconds_to_ns(t_s)
        data = encode_rgb(rgb, self.encoding.image_format, self.encoding.jpeg_quality)
        msg = CompressedImage(timestamp=_stamp(t_ns), frame_id=camera, data=data, format=self.encoding.image_format)
        self._emit(self._camera(camera, kind), msg, t_ns)
        self._logged(camera_topic(camera, kind), t_ns)

    def log_image(self, t_s: float, camera: str, rgb: np.ndarray) -> None:
        """Log a camera frame on ``/camera/<camera>/image``.

        Args:
            t_s: simulation time, seconds.
            camera: camera name (also the image's frame id).
            rgb: (H, W, 3) uint8 RGB.
        """
        self._log_compressed(t_s, camera, "image", rgb)
        self._next_image_t_s = next_on_grid(t_s, self.rates.image_rate_hz)

    def log_camera_frame(self, t_s: float, camera: str, data: mujoco.MjData, renderer: Any) -> None:
        """Log a stream frame of ``camera`` rendered now from ``data`` by ``renderer``
        (a :class:`hsim.world.render.CameraRenderer`); see :meth:`log_image`."""
        self.log_image(t_s, camera, renderer.rgb(data))

    def log_overlay(self, t_s: float, camera: str, rgb: np.ndarray) -> None:
        """Log an annotated decision frame (see :func:`draw_overlay`) on ``/camera/<camera>/overlay``."""
        self._log_compressed(t_s, camera, "overlay", rgb)

    def log_depth(self, t_s: float, camera: str, depth_m: np.ndarray) -> None:
        """Log a depth image on ``/camera/<camera>/depth`` (RawImage, encoding 32FC1).

        Args:
            depth_m: (H, W) float32 (float64 is cast), z in the camera frame, metres.
        """
        self._check_open()
        depth = np.ascontiguousarray(depth_m, dtype=np.float32)
        if depth.ndim != 2:
            raise ValueError(f"depth_m must be (H, W), got shape {depth.shape}")
        t_ns = seconds_to_ns(t_s)
        h, w = depth.shape
        data = depth.astype("<f4", copy=False).tobytes()
        msg = RawImage(timestamp=_stamp(t_ns), frame_id=camera, width=w, height=h, encoding="32FC1",
                       step=4 * w, data=data)
        self._emit(self._camera(camera, "depth"), msg, t_ns)
        self._logged(camera_topic(camera, "depth"), t_ns)

    def log_calibration(self, t_s: float, camera: str, K: np.ndarray, width: int, height: int,
                        T_world_cam: np.ndarray) -> None:
        """Log the camera's calibration and its pose.

        Writes ``/camera/<camera>/calibration`` (CameraCalibration, frame id = camera,
        no distortion, P = [K | 0]) and a ``/tf`` message ``world -> <camera>``.

        Args:
            K: (3, 3) intrinsics, pixels (OpenCV convention).
            width, height: image size, pixels.
            T_world_cam: (4, 4) camera pose in the world, OpenCV camera frame
                (x right, y down, z forward, as Foxglove expects), metres.
        """
        self._check_open()
        K = np.asarray(K, dtype=np.float64)
        T = np.asarray(T_world_cam, dtype=np.float64)
        if K.shape != (3, 3) or T.shape != (4, 4):
            raise ValueError(f"K must be (3, 3) and T_world_cam (4, 4), got {K.shape} and {T.shape}")
        t_ns = seconds_to_ns(t_s)
        P = np.hstack([K, np.zeros((3, 1))])
        msg = CameraCalibration(
            timestamp=_stamp(t_ns), frame_id=camera, width=int(width), height=int(height),
            distortion_model="plumb_bob", D=[0.0] * 5, K=K.reshape(9).tolist(),
            R=np.eye(3).reshape(9).tolist(), P=P.reshape(12).tolist(),
        )
        self._emit(self._camera(camera, "calibration"), msg, t_ns)
        self._logged(camera_topic(camera, "calibration"), t_ns)
        self.log_transforms(t_s, {camera: (T[:3, 3], quat_wxyz_from_matrix(T[:3, :3]))}, _schedule=False)

    def log_transforms(self, t_s: float, poses: Mapping[str, tuple[np.ndarray, np.ndarray]],
                       *, _schedule: bool = True) -> None:
        """Log world poses on ``/tf`` (one FrameTransforms message, parent frame ``world``).

        Args:
            t_s: simulation time, seconds.
            poses: child frame id (a MuJoCo body name such as ``SquareNut_main``, or
                ``ee`` / ``target`` / a camera) -> (pos (3,) metres in world,
                quat (4,) w, x, y, z, child-to-world rotation).
        """
        self._check_open()
        t_ns = seconds_to_ns(t_s)
        stamp = _stamp(t_ns)
        transforms = []
        for name, (pos, quat_wxyz) in poses.items():
            p = np.asarray(pos, dtype=np.float64).reshape(3)
            q = np.asarray(quat_wxyz, dtype=np.float64).reshape(4)
            transforms.append(FrameTransform(
                timestamp=stamp, parent_frame_id=WORLD_FRAME, child_frame_id=str(name),
                translation=Vector3(x=float(p[0]), y=float(p[1]), z=float(p[2])),
                rotation=Quaternion(x=float(q[1]), y=float(q[2]), z=float(q[3]), w=float(q[0])),
            ))
        self._emit(self._tf, FrameTransforms(transforms=transforms), t_ns)
        self._logged(TOPIC_TF, t_ns)
        if _schedule:
            self._next_state_t_s = next_on_grid(t_s, self.rates.state_rate_hz)

    def log_joint_states(self, t_s: float, names: Sequence[str], positions: np.ndarray | Sequence[float],
                         velocities: np.ndarray | Sequence[float] | None = None,
                         efforts: np.ndarray | Sequence[float] | None = None) -> None:
        """Log joint states on ``/joint_states`` (foxglove.JointStates).

        Args:
            names: N joint names (robosuite's, e.g. ``robot0_joint1``).
            positions: (N,) rad (revolute) or m (prismatic).
            velocities: (N,) rad/s or m/s, or None.
            efforts: (N,) N·m or N, or None.
        """
        self._check_open()
        n = len(names)
        cols = []
        for label, arr in (("positions", positions), ("velocities", velocities), ("efforts", efforts)):
            if arr is None:
                cols.append([None] * n)
                continue
            a = np.asarray(arr, dtype=np.float64).reshape(-1)
            if a.shape != (n,):
                raise ValueError(f"{label} has {a.shape[0]} values for {n} joint names")
            cols.append(a.tolist())
        t_ns = seconds_to_ns(t_s)
        joints = [JointState(name=str(nm), position=p, velocity=v, effort=e)
                  for nm, p, v, e in zip(names, *cols)]
        self._emit(self._joints, JointStates(timestamp=_stamp(t_ns), joints=joints), t_ns)
        self._logged(TOPIC_JOINT_STATES, t_ns)
        self._next_state_t_s = next_on_grid(t_s, self.rates.state_rate_hz)

    def _log_json(self, topic: str, t_s: float, message: Any) -> None:
        """Log one of hsim's message dataclasses on its topic (channel and JSON schema made on first use)."""
        self._check_open()
        cls = MESSAGE_OF_TOPIC[topic]
        if not isinstance(message, cls):
            raise TypeError(f"{topic} takes a {cls.__name__}, got {type(message).__name__}")
        channel = self._json_channels.get(topic)
        if channel is None:
            channel = self._json_channels[topic] = foxglove.Channel(topic, schema=json_schema(cls), context=self._ctx)
        t_ns = seconds_to_ns(t_s)
        data = json.dumps(to_jsonable(message), allow_nan=False).encode("utf-8")
        self._emit(channel, data, t_ns)
        self._logged(topic, t_ns)

    def log_decision(self, t_s: float, decision: DecisionMessage) -> None:
        """Log a perception decision on ``/hsim/decision`` (and its keypoints for the image panel), then flush."""
        self._log_json(TOPIC_DECISION, t_s, decision)
        if decision.camera and decision.pixels_uv:
            self.log_keypoints(t_s, decision.camera,
                               [[math.nan if c is None else c for c in uv] for uv in decision.pixels_uv],
                               decision.labels)
        self.flush()

    def log_keypoints(self, t_s: float, camera: str, pixels_uv: np.ndarray | Sequence[Sequence[float]],
                      labels: Sequence[str] | None = None) -> None:
        """Log keypoints as ``/camera/<camera>/keypoints`` (ImageAnnotations: circles + labels).

        :meth:`log_decision` calls this when the decision names its ``camera`` and
        ``pixels_uv``. Pixels are OpenCV's (the centre of pixel (r, c) at (c, r));
        Foxglove puts the origin at the top-left pixel's corner, hence the +0.5.
        """
        self._check_open()
        pts = np.asarray(pixels_uv, dtype=np.float64).reshape(-1, 2)
        names = list(labels) if labels is not None else [str(i) for i in range(len(pts))]
        t_ns = seconds_to_ns(t_s)
        stamp = _stamp(t_ns)
        colour = Color(r=1.0, g=0.2, b=0.2, a=1.0)
        circles, texts = [], []
        for (u, v), name in zip(pts, names):
            if not (math.isfinite(u) and math.isfinite(v)):
                continue
            x, y = float(u) + 0.5, float(v) + 0.5
            circles.append(CircleAnnotation(timestamp=stamp, position=Point2(x=x, y=y), diameter=8.0, thickness=1.5,
                                            outline_color=colour, fill_color=Color(r=0.0, g=0.0, b=0.0, a=0.0)))
            texts.append(TextAnnotation(timestamp=stamp, position=Point2(x=x + 6.0, y=y - 6.0),
                                        text=str(name), font_size=10.0, text_color=colour,
                                        background_color=Color(r=0.0, g=0.0, b=0.0, a=0.5)))
        self._emit(self._camera(camera, "keypoints"), ImageAnnotations(circles=circles, texts=texts), t_ns)
        self._logged(camera_topic(camera, "keypoints"), t_ns)

    def log_scene(self, t_s: float, drawings: Sequence[Drawing]) -> None:
        """Log 3D drawings (:mod:`hsim.log.scene3d`) as one ``foxglove.SceneUpdate`` on ``/hsim/scene``.

        ``t_s`` may lie before the latest logged time (a primitive's planned path is drawn once it is
        known, stamped at the primitive's start); MCAP readers order messages by log time.
        """
        self._check_open()
        if self._scene is None:
            self._scene = SceneUpdateChannel(TOPIC_SCENE, context=self._ctx)
        t_ns = seconds_to_ns(t_s)
        self._emit(self._scene, scene_update(t_ns, drawings), t_ns)
        self._logged(TOPIC_SCENE, t_ns)

    def log_label(self, t_s: float, label: LabelMessage) -> None:
        """Log a demonstration frame's ground truth on ``/hsim/label``."""
        self._log_json(TOPIC_LABEL, t_s, label)

    def log_wrist(self, t_s: float, wrist: WristMessage) -> None:
        """Log the wrist force-torque sensor on ``/hsim/wrist`` (with each state sample)."""
        self._log_json(TOPIC_WRIST, t_s, wrist)

    def log_event(self, t_s: float, event: EventMessage) -> None:
        """Log a discrete event on ``/hsim/event``."""
        self._log_json(TOPIC_EVENT, t_s, event)

    # -- closing ---------------------------------------------------------------------
    @property
    def closed(self) -> bool:
        return self._closed

    @property
    def last_t_s(self) -> float:
        """The latest simulation time logged so far, seconds."""
        return self._last_t_ns * 1e-9

    def close(self, outcome: Outcome | None = None) -> EpisodeMessage | None:
        """Write ``/hsim/episode`` as the last message and close the file.

        Args:
            outcome: how the episode ended (None: it ended without one, which is recorded as
                interrupted). Seed, scene, perception, checkpoint, times, counts and package
                versions are added.
        Returns:
            The episode message as written; None when already closed (closing twice is a no-op)
            or when a write had failed (the file is closed as it is, without one).
        Raises:
            DiskFull / OutputError: a write failed while closing, or earlier without having been
                raised yet.
        """
        if self._closed:
            return None
        if self._failure is not None:  # already raised to the caller: close quietly
            self._close_files()
            return None
        if outcome is None:
            outcome = Outcome(False, Failure(FailureKind.CRASHED, "the episode ended without an outcome"))
        failure = outcome.failure
        record = EpisodeMessage(
            success=bool(outcome.success), failure=None if failure is None else failure.detail,
            failure_kind=None if failure is None else failure.kind, interrupted=bool(outcome.interrupted),
            seed=self.seed, scene=self.scene, perception=self.perception, checkpoint=self.checkpoint,
            sim_s=self.last_t_s, wall_s=time.perf_counter() - self._wall_start, versions=package_versions(),
            message_counts=dict(self.counts), schema_version=EPISODE_SCHEMA_VERSION, stats=outcome.stats,
            appearance=self.appearance,
        )
        try:
            # Last message: at the last logged time, so it sorts last in log-time order too.
            self._log_json(TOPIC_EPISODE, self.last_t_s, record)
        except BaseException:
            self._close_files()
            raise
        self._close_files()
        if self._file.error is not None:
            self._failure = write_error(self.path, self._file.error, "episode log")
            raise type(self._failure)(str(self._failure))
        return record

    def _close_files(self) -> None:
        """Close foxglove-sdk's writer (finishing the file) and the file under it."""
        self._closed = True
        try:
            with stops_held():
                self._writer.close()
        except Exception:
            if self._file.error is None:
                self._file.close()
                raise
        self._file.close()

    def __enter__(self) -> "EpisodeLogger":
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        if not self._closed:
            self.close(interrupted_outcome(exc_type, exc))
        # the exception, if any, propagates
