"""MCAP logging off the physics process: a writer process that owns the episode files.

Logging costs the closed loop two things per simulated second: encoding and
writing ~100 ``/tf`` and ``/joint_states`` messages, and rendering and
compressing the camera stream (an RGB render of this scene is ~30 ms in
software GL, more than the physics of a third of a simulated second). On a
machine with a spare core neither has to happen in the physics process.

:class:`LogWriterProcess` is a child process (``spawn``) that owns the
:class:`hsim.log.writer.EpisodeLogger` of the current episode and its own
:class:`hsim.world.render.CameraRenderer`. :class:`ProcessEpisodeLogger` is the
physics side: the same methods as ``EpisodeLogger``; each call is pickled at
once (so later changes to the caller's arrays cannot leak in) and sent in
batches through a pipe. A stream frame is sent as the kinematic state the
renderer reads (body, geom, site, camera and light poses, ~25 kB), so the
child renders exactly the image the physics process would have rendered at
that instant; a test checks the two are pixel-identical.

Order and durability are unchanged: the child executes the calls in the order
they were made, so the file's message order is the same as with in-process
logging; ``close`` waits for the child to finish the file. The child ignores
SIGINT and SIGTERM (a Ctrl-C reaches the whole process group; the physics
process handles it and closes the episode; SIGINT from its first instruction,
:func:`hsim.signals.start_quietly`, so a Ctrl-C while it boots prints
nothing), and if the physics process dies without closing, the child sees the pipe close, finishes the file as
interrupted and exits. So even a hard kill of the physics process leaves a
complete file; a hard kill of both leaves what reached the disk, as before.

A call that fails in the child (a full disk above all) is reported to the
physics side at once: its next send raises the error
(:class:`~hsim.errors.DiskFull`, :class:`~hsim.errors.OutputError` or
:class:`LogWriterError`), the child writes nothing more of that episode and
closes its file as it is; the next episode starts a new file as always.

``HSIM_LOG_PROFILE=1`` makes the child print its seconds per kind of call at
each close (where the writer's time goes).

Use it only where a core is free: with ``hsim run --workers N`` every core
already runs an episode (and pool workers may not have children), so the
runner logs in-process there.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import pickle
import sys
import time
from pathlib import Path
from types import TracebackType
from typing import Any, Mapping, Sequence

import mujoco
import numpy as np

from hsim.errors import DiskFull, HsimError, OutputError
from hsim.failures import Failure, FailureKind, Outcome, interrupted_outcome
from hsim.log.messages import DecisionMessage, EpisodeMessage, EventMessage, LabelMessage, WristMessage
from hsim.log.images import encode_rgb
from hsim.log.writer import EpisodeLogger, LogRates, episode_path, is_due, next_on_grid
from hsim.outputs import is_disk_full
from hsim.signals import STOP_SIGNALS, ignore_stop_signals, start_quietly, stops_held

#: The MjData fields ``mjv_updateScene`` reads to draw a frame: what a stream
#: frame carries from the physics process to the writer.
KINEMATIC_FIELDS = ("xpos", "xmat", "xquat", "xipos", "ximat", "geom_xpos", "geom_xmat",
                    "site_xpos", "site_xmat", "cam_xpos", "cam_xmat", "light_xpos", "light_xdir",
                    "mocap_pos", "mocap_quat", "qpos")

_BATCH_CALLS = 32  # calls buffered before a send (one pipe write per ~0.15 s of sim time at 50 Hz)
_CLOSE_TIMEOUT_S = 120.0
_PROFILE = bool(os.environ.get("HSIM_LOG_PROFILE"))
_prof: dict[str, float] = {}


class LogWriterError(HsimError):
    """The log writer process failed or died; the message says what it reported."""


def _failure_kind(exc: BaseException) -> str:
    """How the child names a failed call to the physics side: "disk_full", "output" or "error"."""
    if is_disk_full(exc):
        return "disk_full"
    return "output" if isinstance(exc, OutputError) else "error"


def _failure_error(kind: str, message: str, path: Path) -> HsimError:
    """The physics side's exception for a failure the child reported while writing ``path``."""
    if kind == "disk_full":
        return DiskFull(message)
    if kind == "output":
        return OutputError(message)
    return LogWriterError(f"{path}: the log writer failed: {message}")


def kinematic_state(data: mujoco.MjData) -> dict[str, np.ndarray]:
    """Copies of the fields a renderer reads from ``data`` (see :data:`KINEMATIC_FIELDS`)."""
    return {name: getattr(data, name).copy() for name in KINEMATIC_FIELDS}


def apply_kinematic_state(data: mujoco.MjData, state: Mapping[str, np.ndarray]) -> None:
    """Write a :func:`kinematic_state` snapshot into ``data`` (same model)."""
    for name, value in state.items():
        getattr(data, name)[...] = value


# -- the child --------------------------------------------------------------------


def _serve(conn: Any, scene_path: str, camera: str, width_px: int, height_px: int, antialias: bool) -> None:
    """The writer's main loop: execute batches of logger calls until told to exit."""
    ignore_stop_signals(STOP_SIGNALS)  # (it started with them blocked: start_quietly)
    # (importing hsim set MUJOCO_GL and LP_NUM_THREADS=1: llvmpipe on one thread,
    # so the child never takes the physics process's core for its rasteriser)
    from hsim.world.render import CameraRenderer
    from hsim.scene import load

    scene = load(scene_path)
    data = mujoco.MjData(scene.model)
    renderer = CameraRenderer(scene.model, camera, width_px, height_px, antialias=antialias)
    logger: EpisodeLogger | None = None
    error: str | None = None
    encode_rgb(renderer.rgb(data), "png")  # first draw compiles llvmpipe's shaders: do it before ready
    conn.send(("ready",))
    try:
        while True:
            try:
                batch = conn.recv()
            except EOFError:  # the physics process died without closing
                if logger is not None and not logger.closed:
                    logger.close(Outcome(False, Failure(FailureKind.INTERRUPTED, "interrupted (the physics process "
                                                        "ended without closing the log)"), interrupted=True))
                return
            for blob in batch:
                op, args, kwargs = pickle.loads(blob)
                _t0 = time.perf_counter()
                try:
                    if op == "open":
                        logger, error = None, None
                        logger = EpisodeLogger(*args, **kwargs)
                    elif op == "close":
                        record = logger.close(*args) if logger is not None else None
                        conn.send(("closed", record, error))
                        logger = None
                    elif op == "exit":
                        return
                    elif error is not None or logger is None:
                        pass  # after a failure nothing more is written (the physics side has been told)
                    elif op == "frame":
                        t_s, cam, state = args
                        apply_kinematic_state(data, state)
                        logger.log_image(t_s, cam, renderer.rgb(data))
                    elif op == "tf":
                        t_s, names, pose_rows, schedule = args
                        logger.log_transforms(t_s, {n: (r[:3], r[3:]) for n, r in zip(names, pose_rows)},
                                              _schedule=schedule)
                    else:
                        getattr(logger, op)(*args, **kwargs)
                except Exception as exc:  # told to the physics side at once; the episode's file stops there
                    if error is None:
                        error = f"{op}: {type(exc).__name__}: {exc}"
                        conn.send(("failed", _failure_kind(exc), str(exc) if isinstance(exc, HsimError) else error))
                    if op == "close":
                        conn.send(("closed", None, error))
                        logger = None
                if _PROFILE:
                    _prof[op] = _prof.get(op, 0.0) + time.perf_counter() - _t0
                    if op == "close":
                        print("log writer profile s:", {k: round(v, 3) for k, v in _prof.items()}, file=sys.stderr)
    finally:
        renderer.close()


# -- the physics side -------------------------------------------------------------


class LogWriterProcess:
    """A writer child process for one run (one per physics process).

    Args:
        scene_path: the scene file; the child loads and compiles it itself.
        camera, width_px, height_px: the camera the stream frames come from.
        antialias: render stream frames exactly as the perception renderer does
            (True: what demonstrations need, their frames are training data) or
            without multisampling (False: preview quality, about half the cost in
            software GL; decision frames are logged as perceived either way).
    """

    def __init__(self, scene_path: str | Path, camera: str, width_px: int, height_px: int,
                 antialias: bool = True) -> None:
        ctx = mp.get_context("spawn")
        self._conn, child_conn = ctx.Pipe(duplex=True)
        self._proc = ctx.Process(target=_serve, args=(child_conn, str(scene_path), camera, width_px, height_px,
                                                      antialias),
                                 name="hsim-log-writer", daemon=True)
        self.camera = camera
        self._ready = False
        try:
            start_quietly(self._proc)  # deaf to a Ctrl-C from its first instruction: no traceback while it boots
        except BaseException:  # (a Ctrl-C held back during the start arrives right after it)
            if self._proc.pid is not None:
                self._proc.kill()
                self._proc.join(5.0)
            self._conn.close()
            raise
        finally:
            child_conn.close()

    def wait_ready(self, timeout_s: float = _CLOSE_TIMEOUT_S) -> None:
        """Block until the child has booted (imports, scene, GL context: a few seconds)."""
        if not self._ready:
            reply = self._recv(timeout_s)
            if reply != ("ready",):
                raise LogWriterError(f"the log writer process answered {reply!r} instead of ready")
            self._ready = True

    def open(self, out_dir: str | Path, seed: int, **kwargs: Any) -> "ProcessEpisodeLogger":
        """Start an episode file; keyword arguments are :class:`EpisodeLogger`'s."""
        self.wait_ready()
        return ProcessEpisodeLogger(self, out_dir, seed, **kwargs)

    def _send(self, batch: list[bytes]) -> None:
        if not self._proc.is_alive():
            raise LogWriterError(f"the log writer process exited (code {self._proc.exitcode})")
        try:
            with stops_held():  # a stop waits for the whole message: half of one would garble the pipe
                self._conn.send(batch)
        except (BrokenPipeError, ConnectionResetError, EOFError) as exc:
            raise LogWriterError(f"the log writer process is gone ({type(exc).__name__})") from exc

    def _recv(self, timeout_s: float) -> Any:
        if not self._conn.poll(timeout_s):
            raise LogWriterError(f"the log writer process did not answer within {timeout_s:.0f} s")
        try:
            with stops_held():  # (the message is there: poll said so; read it whole)
                return self._conn.recv()
        except EOFError as exc:
            raise LogWriterError(f"the log writer process died (code {self._proc.exitcode})") from exc

    def _poll(self) -> Any:
        """A message the child sent unasked (a failure report), or None; never blocks."""
        try:
            if not self._conn.poll(0):
                return None
            with stops_held():
                return self._conn.recv()
        except (EOFError, OSError) as exc:
            raise LogWriterError(f"the log writer process died (code {self._proc.exitcode})") from exc

    def close(self) -> None:
        """Stop the child (it finishes nothing more: close episodes first)."""
        if not self._ready and self._proc.is_alive():  # still booting (a Ctrl-C at start-up): it holds no file
            self._proc.kill()
            self._proc.join(5.0)
        if self._proc.is_alive():
            try:
                self._conn.send([pickle.dumps(("exit", (), {}))])
            except (BrokenPipeError, ConnectionResetError, OSError):
                pass
            self._proc.join(10.0)
            if self._proc.is_alive():
                self._proc.terminate()
                self._proc.join(5.0)
        self._conn.close()

    def __enter__(self) -> "LogWriterProcess":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class ProcessEpisodeLogger:
    """:class:`EpisodeLogger`'s interface, executed by a :class:`LogWriterProcess`.

    Scheduling (``due_image`` / ``due_state``) runs here, on the same grid as
    ``EpisodeLogger``'s; everything that encodes or writes runs in the child.
    """

    def __init__(self, writer: LogWriterProcess, out_dir: str | Path, seed: int, *,
                 rates: LogRates | None = None, **kwargs: Any) -> None:
        self.rates = rates if rates is not None else LogRates()
        self.path = episode_path(out_dir, seed)
        self._writer = writer
        self._batch: list[bytes] = []
        self._closed = False
        self._failure: HsimError | None = None  # what the child reported, once raised here
        self._next_image_t_s = 0.0
        self._next_state_t_s = 0.0
        self._call("open", out_dir, seed, rates=self.rates, **kwargs)
        self._send()

    # -- plumbing ----------------------------------------------------------------
    def _call(self, op: str, *args: Any, **kwargs: Any) -> None:
        if self._closed:
            raise RuntimeError(f"{self.path}: the episode logger is closed")
        if self._failure is not None and op != "close":  # nothing more is written after a failed write
            raise type(self._failure)(str(self._failure))
        self._batch.append(pickle.dumps((op, args, kwargs), protocol=pickle.HIGHEST_PROTOCOL))
        if len(self._batch) >= _BATCH_CALLS and op != "close":  # close's reply is read by close()
            self._send()

    def _send_batch(self) -> None:
        if self._batch:
            batch, self._batch = self._batch, []
            self._writer._send(batch)

    def _send(self) -> None:
        """Send the buffered calls, then raise a failure the child has reported meanwhile (a full disk)."""
        self._send_batch()
        reply = self._writer._poll()
        if reply is not None:
            self._failed(reply)

    def _failed(self, reply: Any) -> None:
        if not (isinstance(reply, tuple) and len(reply) == 3 and reply[0] == "failed"):
            raise LogWriterError(f"the log writer process sent {reply!r} unasked")
        if self._failure is None:
            self._failure = _failure_error(reply[1], reply[2], self.path)
            raise type(self._failure)(str(self._failure))

    # -- scheduling (the same grid as EpisodeLogger's) -----------------------------
    def due_image(self, t_s: float) -> bool:
        return is_due(t_s, self._next_image_t_s)

    def due_state(self, t_s: float) -> bool:
        return is_due(t_s, self._next_state_t_s)

    # -- the logger's methods -----------------------------------------------------
    def log_camera_frame(self, t_s: float, camera: str, data: mujoco.MjData, renderer: Any = None) -> None:
        """A stream frame of ``camera`` as ``data`` is now; rendered by the child."""
        self._call("frame", t_s, camera, kinematic_state(data))
        self._next_image_t_s = next_on_grid(t_s, self.rates.image_rate_hz)
        self._send()  # start the render now, while the physics goes on

    def log_image(self, t_s: float, camera: str, rgb: np.ndarray) -> None:
        self._call("log_image", t_s, camera, rgb)
        self._next_image_t_s = next_on_grid(t_s, self.rates.image_rate_hz)

    def log_overlay(self, t_s: float, camera: str, rgb: np.ndarray) -> None:
        self._call("log_overlay", t_s, camera, rgb)

    def log_depth(self, t_s: float, camera: str, depth_m: np.ndarray) -> None:
        self._call("log_depth", t_s, camera, depth_m)

    def log_calibration(self, t_s: float, camera: str, K: np.ndarray, width: int, height: int,
                        T_world_cam: np.ndarray | None = None) -> None:
        self._call("log_calibration", t_s, camera, K, width, height, T_world_cam)

    def log_transforms(self, t_s: float, poses: Mapping[str, tuple[np.ndarray, np.ndarray]],
                       *, _schedule: bool = True) -> None:
        # one (n, 7) array pickles ~10x faster than a dict of 2n small arrays
        rows = np.empty((len(poses), 7))
        for row, (pos, quat) in zip(rows, poses.values()):
            row[:3], row[3:] = pos, quat
        self._call("tf", t_s, tuple(poses), rows, _schedule)
        if _schedule:
            self._next_state_t_s = next_on_grid(t_s, self.rates.state_rate_hz)

    def log_joint_states(self, t_s: float, names: Sequence[str], positions: Any, velocities: Any = None,
                         efforts: Any = None) -> None:
        self._call("log_joint_states", t_s, tuple(names), *(None if a is None else np.asarray(a, dtype=np.float64)
                                                            for a in (positions, velocities, efforts)))
        self._next_state_t_s = next_on_grid(t_s, self.rates.state_rate_hz)

    def log_decision(self, t_s: float, decision: DecisionMessage) -> None:
        self._call("log_decision", t_s, decision)
        self._send()

    def log_keypoints(self, t_s: float, camera: str, pixels_uv: Any, labels: Sequence[str] | None = None) -> None:
        self._call("log_keypoints", t_s, camera, pixels_uv, labels)

    def log_label(self, t_s: float, label: LabelMessage) -> None:
        self._call("log_label", t_s, label)

    def log_scene(self, t_s: float, drawings: Sequence[Any]) -> None:
        self._call("log_scene", t_s, tuple(drawings))

    def log_event(self, t_s: float, event: EventMessage) -> None:
        self._call("log_event", t_s, event)

    def log_wrist(self, t_s: float, wrist: WristMessage) -> None:
        self._call("log_wrist", t_s, wrist)

    def flush(self) -> None:
        self._call("flush")
        self._send()

    # -- closing -------------------------------------------------------------------
    @property
    def closed(self) -> bool:
        return self._closed

    def close(self, outcome: Outcome | None = None) -> EpisodeMessage | None:
        """Finish the file in the child and wait for it; returns the episode message.

        Returns None when already closed, or when a failure the child reported was already raised.

        Raises:
            DiskFull / OutputError: a write of the episode failed and had not been raised yet.
            LogWriterError: the child reported another error during the episode, or died.
        """
        if self._closed:
            return None
        self._call("close", outcome)
        self._closed = True
        self._send_batch()
        raised = self._failure is not None
        reported: HsimError | None = None
        while True:
            reply = self._writer._recv(_CLOSE_TIMEOUT_S)
            if isinstance(reply, tuple) and reply and reply[0] == "failed":
                reported = reported or _failure_error(reply[1], reply[2], self.path)
                continue
            break
        tag, record, error = reply
        if raised:
            return None
        if reported is not None:
            self._failure = reported
            raise reported
        if error is not None:
            raise LogWriterError(f"{self.path}: the log writer failed: {error}")
        return record

    def __enter__(self) -> "ProcessEpisodeLogger":
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        if not self._closed:
            self.close(interrupted_outcome(exc_type, exc))
