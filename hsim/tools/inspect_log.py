"""``hsim inspect``: summarise an episode log or a run folder; export video / frames.

- :func:`inspect_path` -> a JSON-able dict: for an episode file its duration,
  topics (schema, count, rate), outcome and decision timeline (sub-task,
  pixels, 3D target, and the result of the primitive that followed); for a run
  folder a table of its episodes with the success rate from the episode files
  and from ``summary.json``.
- :func:`format_inspection` -> the same as text for a terminal.
- :func:`write_video` -> an MP4 (OpenCV, mp4v) of a camera stream with the
  decision overlays in place of the frames they annotate, read back to check.
- :func:`write_frames` -> the same frames as PNG files.

A truncated episode file raises :class:`hsim.errors.TruncatedMcap` (one line,
with the recovered message count); inside a run folder it is listed as
truncated instead.
"""

from __future__ import annotations

import dataclasses
import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import mujoco
import numpy as np

from hsim.errors import HsimError, McapReadError, OutputError
from hsim.outputs import SUMMARY_FILE, check_output_file, check_output_folder
from hsim.outputs import read_summary as read_summary_file
from hsim.log.messages import EventKind
from hsim.log.reader import EpisodeLog, ImageRecord, read_episode, truncation_message
from hsim.success.base import WorldPoints
from hsim.schema import to_jsonable

@dataclass(frozen=True)
class InspectRequest:
    """What ``hsim inspect`` looks at and exports.

    Attributes:
        path: an episode_<seed>.mcap file or a run folder (hsim run --out DIR).
        video: write the camera stream with decision overlays as an MP4 (OpenCV mp4v).
        frames: write the same frames as PNGs into this folder.
        camera: camera for --video / --frames (default: the first in the log).
        foxglove_layout: write a Foxglove layout for this log (or the run's first episode) as JSON: the camera
            with its keypoints and 3D scene, the decision frame, a 3D panel, the decision timeline and joint plots
            (Foxglove: Layouts, Import from file).
    """

    path: Path = field(metadata={"positional": True})
    video: Path | None = field(default=None, metadata={"metavar": "OUT.mp4"})
    frames: Path | None = field(default=None, metadata={"metavar": "DIR"})
    camera: str | None = None
    foxglove_layout: Path | None = field(default=None, metadata={"metavar": "FILE.json"})


EE_FRAME = "ee"
EPISODE_GLOB = "episode_*.mcap"
_SEED_RE = re.compile(r"episode_(-?\d+)\.mcap$")


# -- success from the log alone ------------------------------------------------------


def success_from_log(log: EpisodeLog, task: Any, ee_frame: str = EE_FRAME) -> dict[str, Any] | None:
    """Recompute the task's success rule from the last logged ``/tf`` poses.

    Needs, in ``/tf``: each task object's body (e.g. ``SquareNut_main``), each target
    body (``peg1``; static, logging it once suffices) and the gripper's grip site as
    ``ee_frame`` (or under the grip site's own name).

    Args:
        log: a read episode.
        task: an :class:`hsim.world.task.Task`.
    Returns:
        {"success": bool, "objects": {object: bool}}, or None if a frame is missing.
    """
    poses = log.final_poses()
    grip = poses.get(ee_frame) or poses.get(task.robot.grip_site)
    try:
        world = WorldPoints(objects={o.name: poses[o.body].pos_m for o in task.objects},
                            bodies={b: poses[b].pos_m for b in task.success.target_bodies},
                            grip_world_m=None if grip is None else grip.pos_m,
                            object_bodies={o.name: o.body for o in task.objects},
                            finger_bodies=tuple(task.robot.finger_bodies))
    except KeyError:
        return None
    if grip is None:
        return None
    if task.success.needs_contacts:
        contacts = contacts_from_log(log, task)
        if contacts is None:
            return None
        world = dataclasses.replace(world, contacts=contacts)
    per_object = task.success.judge(world, task.table_top_z_m)
    return {"success": all(per_object.values()), "objects": per_object}


def contacts_from_log(log: EpisodeLog, task: Any) -> frozenset[tuple[str, str]] | None:
    """The contacts of the last logged state: the logged scene compiled, the last ``/joint_states`` and the
    objects' ``/tf`` of one instant written into it, forwarded (MuJoCo's collision finds the same contacts the
    run's own state had). None when the scene file or such a state is missing."""
    from hsim.demos.rerender import kinematic_states, set_state
    from hsim.scene import load
    from hsim.world.truth import contact_pairs

    states = kinematic_states(log, task)
    scene_path = log.outcome.scene if log.outcome else None
    if not states or not scene_path or not Path(str(scene_path)).is_file():
        return None
    try:
        scene = load(str(scene_path))
    except (HsimError, OSError, ValueError):
        return None
    data = mujoco.MjData(scene.model)
    set_state(scene, data, states[max(states)])
    return contact_pairs(scene.model, data)


def _task_for(scene: Any) -> Any:
    """The task data next to a logged scene path, or None (missing / unreadable)."""
    if not scene:
        return None
    from hsim.world.task import load_task, task_path_for

    try:
        return load_task(task_path_for(Path(str(scene))))
    except (HsimError, OSError, ValueError, KeyError, TypeError):
        return None


def _recomputed(log: EpisodeLog) -> dict[str, Any] | None:
    task = _task_for(log.outcome.scene if log.outcome else None)
    return None if task is None else success_from_log(log, task)


# -- one episode -------------------------------------------------------------------


def _result_after(log: EpisodeLog, t_from_s: float, t_to_s: float) -> dict[str, Any] | None:
    """The first ``primitive_end`` event in [t_from, t_to)."""
    for ev in log.events:
        if ev.t_s < t_from_s - 1e-9 or ev.t_s >= t_to_s - 1e-9:
            continue
        if ev.kind is EventKind.PRIMITIVE_END:
            m = ev.message
            return {"t_s": ev.t_s, "kind": m.kind.value, "primitive": m.primitive, "success": m.success,
                    "reason": m.reason}
    return None


def decision_timeline(log: EpisodeLog) -> list[dict[str, Any]]:
    """One entry per decision: t_s, sub_task, labels, pixels_uv, confidence, target_world_m, result."""
    out = []
    for i, dec in enumerate(log.decisions):
        t_next = log.decisions[i + 1].t_s if i + 1 < len(log.decisions) else math.inf
        d = dec.message
        out.append({
            "t_s": dec.t_s,
            "sub_task": d.sub_task,
            "labels": d.labels,
            "pixels_uv": d.pixels_uv,
            "confidence": d.confidence,
            "target_world_m": d.target_world_m,
            "result": _result_after(log, dec.t_s, t_next),
        })
    return out


def _episode_dict(log: EpisodeLog, size_bytes: int) -> dict[str, Any]:
    duration = log.duration_s
    return {
        "kind": "episode",
        "path": str(log.path),
        "size_bytes": size_bytes,
        "truncated": log.truncated,
        "messages": log.message_count,
        "start_t_s": log.start_t_s,
        "end_t_s": log.end_t_s,
        "duration_s": duration,
        "bytes_per_sim_s": size_bytes / duration if duration > 0 else None,
        "cameras": log.cameras,
        "topics": [
            {"topic": s.topic, "schema": s.schema, "count": s.count, "rate_hz": s.rate_hz,
             "first_t_s": s.first_t_s, "last_t_s": s.last_t_s}
            for s in sorted(log.topics.values(), key=lambda s: s.topic)
        ],
        "outcome": None if log.outcome is None else to_jsonable(log.outcome),
        "success_from_tf": _recomputed(log),
        "events": _event_counts(log),
        "wrist": _wrist_peak(log),
        "decisions": decision_timeline(log),
    }


def _wrist_peak(log: EpisodeLog) -> dict[str, Any] | None:
    """The largest contact force on the hand the wrist sensor measured (``/hsim/wrist``), and when."""
    if not log.wrist:
        return None
    norms = [float(np.linalg.norm(r.message.external_force_world_N)) for r in log.wrist]
    i = int(np.argmax(norms))
    return {"max_external_force_N": norms[i], "at_t_s": log.wrist[i].t_s, "samples": len(norms)}


def _event_counts(log: EpisodeLog) -> dict[str, int]:
    counts: dict[str, int] = {}
    for ev in log.events:
        counts[ev.kind.value] = counts.get(ev.kind.value, 0) + 1
    return counts


def inspect_episode(path: str | Path) -> dict[str, Any]:
    """Summary of one episode file (see module doc). Raises TruncatedMcap if cut short."""
    path = Path(path)
    log = read_episode(path, decode_images=False)
    return _episode_dict(log, path.stat().st_size)


# -- a run folder ------------------------------------------------------------------


def _seed_of(path: Path) -> int | None:
    m = _SEED_RE.search(path.name)
    return int(m.group(1)) if m else None


def read_summary(folder: Path) -> dict[str, Any] | None:
    """The run folder's summary.json (None: there is none); McapReadError, in one line, if it is unreadable."""
    try:
        return read_summary_file(folder)
    except ValueError as exc:
        raise McapReadError(f"{folder / SUMMARY_FILE}: unreadable summary ({exc}); delete it or re-run the "
                            f"episodes") from None


def inspect_run(folder: str | Path) -> dict[str, Any]:
    """Table of a run folder's episodes and its success rate (files and summary.json)."""
    folder = Path(folder)
    summary = read_summary(folder)
    files = sorted(folder.glob(EPISODE_GLOB), key=lambda p: (_seed_of(p) is None, _seed_of(p) or 0, p.name))
    if not files and summary is None:
        raise McapReadError(f"{folder}: no {EPISODE_GLOB} files and no {SUMMARY_FILE}: not a run folder "
                            f"(point at a folder written by 'hsim run --out DIR' or at one .mcap file)")
    by_seed: dict[int, dict[str, Any]] = {}
    for entry in (summary or {}).get("episodes_list", []) or []:
        if isinstance(entry, dict) and "seed" in entry:
            by_seed[int(entry["seed"])] = entry

    rows = []
    for f in files:
        seed = _seed_of(f)
        row: dict[str, Any] = {"seed": seed, "file": f.name, "size_bytes": f.stat().st_size}
        try:
            log = read_episode(f, decode_images=False, allow_truncated=True)
        except McapReadError as exc:
            row.update(status="unreadable", error=str(exc), success=None, failure=None, interrupted=None)
            rows.append(row)
            continue
        out = log.outcome
        row.update(
            status="truncated" if log.truncated else ("complete" if out is not None else "no outcome"),
            success=None if out is None else out.success,
            failure=None if out is None else out.failure,
            failure_kind=None if out is None or out.failure_kind is None else out.failure_kind.value,
            interrupted=None if out is None else out.interrupted,
            sim_s=log.end_t_s,
            wall_s=None if out is None else out.wall_s,
            messages=log.message_count,
            decisions=len(log.decisions),
            max_contact_force_N=(_wrist_peak(log) or {}).get("max_external_force_N"),
        )
        recomputed = _recomputed(log)
        row["success_from_tf"] = None if recomputed is None else recomputed["success"]
        if log.truncated:
            row["error"] = truncation_message(log, row["size_bytes"])
        if seed is None and out is not None:
            row["seed"] = out.seed
        s = by_seed.get(row["seed"]) if row["seed"] is not None else None
        row["summary_success"] = None if s is None else s.get("success")
        rows.append(row)

    seen = {r["seed"] for r in rows}
    for seed, s in sorted(by_seed.items()):
        if seed not in seen:  # listed in summary.json, file missing
            rows.append({"seed": seed, "file": None, "status": "missing", "success": None,
                         "failure": s.get("failure"), "interrupted": None, "summary_success": s.get("success")})

    judged = [r for r in rows if r.get("success") is not None]
    successes = sum(1 for r in judged if r["success"])
    disagree = [r["seed"] for r in rows
                if r.get("success") is not None and r.get("summary_success") is not None
                and bool(r["success"]) != bool(r["summary_success"])]
    tf_disagree = [r["seed"] for r in rows
                   if r.get("success") is not None and r.get("success_from_tf") is not None
                   and bool(r["success"]) != bool(r["success_from_tf"])]
    return {
        "kind": "run",
        "path": str(folder),
        "episodes": len(rows),
        "judged": len(judged),
        "successes": successes,
        "success_rate": successes / len(judged) if judged else None,
        "summary": None if summary is None else {k: summary.get(k) for k in
                                                  ("scene", "perception", "episodes", "successes", "success_rate")},
        "summary_disagrees_for_seeds": disagree,
        "tf_disagrees_for_seeds": tf_disagree,
        "truncated": [r["seed"] for r in rows if r.get("status") == "truncated"],
        "max_contact_force_N": max((r["max_contact_force_N"] for r in rows if r.get("max_contact_force_N")
                                    is not None), default=None),
        "rows": rows,
    }


def check_exports(req: InspectRequest) -> None:
    """Fail before reading the log when --video or --frames cannot be written where asked."""
    if req.video is not None:
        check_output_file(req.video, (".mp4",), what="--video")
    if req.frames is not None:
        check_output_folder(req.frames, what="--frames folder")
    if req.foxglove_layout is not None:
        check_output_file(req.foxglove_layout, (".json",), what="--foxglove-layout")


def inspect_path(path: str | Path) -> dict[str, Any]:
    """:func:`inspect_episode` for a file, :func:`inspect_run` for a folder."""
    path = Path(path)
    if path.is_dir():
        return inspect_run(path)
    if not path.exists():
        raise McapReadError(f"{path}: no such file or folder")
    return inspect_episode(path)


# -- text --------------------------------------------------------------------------


def _fmt(x: Any, nd: int = 3) -> str:
    if x is None:
        return "-"
    if isinstance(x, float):
        return f"{x:.{nd}f}"
    if isinstance(x, (list, tuple)):
        return "[" + ", ".join(_fmt(v, nd) for v in x) + "]"
    return str(x)


def _fmt_outcome(out: dict[str, Any] | None) -> str:
    if out is None:
        return "no /hsim/episode outcome"
    verdict = "SUCCESS" if out.get("success") else "FAILURE"
    parts = [verdict]
    if out.get("failure"):
        parts.append(f"({out['failure']})")
    if out.get("interrupted"):
        parts.append("[interrupted]")
    parts.append(f"seed {out.get('seed')}, scene {out.get('scene') or '-'}, perception {out.get('perception') or '-'}")
    if out.get("checkpoint"):
        parts.append(f"checkpoint {out['checkpoint']}")
    return " ".join(parts)


def format_inspection(info: dict[str, Any]) -> str:
    """Human-readable text of an :func:`inspect_path` result."""
    lines: list[str] = []
    if info["kind"] == "episode":
        size_kb = info["size_bytes"] / 1024
        rate = info["bytes_per_sim_s"]
        lines.append(f"{info['path']}: {info['duration_s']:.2f} s of sim time "
                     f"({info['start_t_s']:.2f}-{info['end_t_s']:.2f}), {info['messages']} messages, "
                     f"{size_kb:.0f} KiB" + (f" ({rate / 1024:.0f} KiB per sim s)" if rate else ""))
        lines.append(f"outcome: {_fmt_outcome(info['outcome'])}")
        rec = info.get("success_from_tf")
        if rec is not None:
            objs = ", ".join(f"{k} {'on' if v else 'off'}" for k, v in rec["objects"].items())
            lines.append(f"success recomputed from /tf: {rec['success']} ({objs})")
        lines.append("topics:")
        w = max((len(t["topic"]) for t in info["topics"]), default=5)
        for t in info["topics"]:
            rate = f"{t['rate_hz']:>7.2f} Hz" if t["count"] >= 3 else f"{'-':>7}   "
            lines.append(f"  {t['topic']:<{w}}  {t['count']:>6}  {rate}  {t['schema']}")
        if info["events"]:
            lines.append("events: " + ", ".join(f"{k} x{v}" for k, v in sorted(info["events"].items())))
        if info.get("wrist"):
            w_ = info["wrist"]
            lines.append(f"wrist: contact force up to {w_['max_external_force_N']:.1f} N "
                         f"(t = {w_['at_t_s']:.2f} s; the sensor less the hand's weight)")
        lines.append(f"decisions ({len(info['decisions'])}):")
        for d in info["decisions"]:
            res = d["result"]
            if res is None:
                res_s = "no result"
            else:
                ok = {True: "ok", False: "FAILED"}.get(res.get("success"), "?")
                res_s = f"{res.get('primitive') or res['kind']} {ok}" + (f" ({res['reason']})" if res.get("reason") else "")
            conf = f" conf {d['confidence']:.2f}" if isinstance(d["confidence"], (int, float)) else ""
            lines.append(f"  t={d['t_s']:7.2f}  {d['sub_task']:<16} px {_fmt(d['pixels_uv'], 1)}{conf}  "
                         f"target {_fmt(d['target_world_m'])} m  -> {res_s}")
        return "\n".join(lines)

    lines.append(f"{info['path']}: {info['episodes']} episodes, {info['successes']}/{info['judged']} successful"
                 + (f" ({100 * info['success_rate']:.1f}%)" if info["success_rate"] is not None else ""))
    s = info["summary"]
    if s is not None:
        sr = s.get("success_rate")
        lines.append(f"summary.json: scene {s.get('scene')}, perception {s.get('perception')}, "
                     f"{s.get('successes')}/{s.get('episodes')} successful"
                     + (f" ({100 * sr:.1f}%)" if isinstance(sr, (int, float)) else ""))
    else:
        lines.append(f"no {SUMMARY_FILE} in the folder")
    if info["summary_disagrees_for_seeds"]:
        lines.append(f"WARNING: summary.json disagrees with the episode files for seeds {info['summary_disagrees_for_seeds']}")
    if info["tf_disagrees_for_seeds"]:
        lines.append(f"WARNING: success recomputed from /tf disagrees with /hsim/episode for seeds {info['tf_disagrees_for_seeds']}")
    if info.get("max_contact_force_N") is not None:
        lines.append(f"wrist: the largest contact force in any episode {info['max_contact_force_N']:.1f} N (/hsim/wrist)")
    lines.append(f"  {'seed':>6}  {'status':<10}  {'result':<8}  {'from tf':<7}  {'sim_s':>7}  {'wall_s':>7}  "
                 f"{'F max N':>7}  failure")
    for r in info["rows"]:
        result = {True: "success", False: "failure", None: "-"}[None if r.get("success") is None else bool(r["success"])]
        tf = {True: "success", False: "failure", None: "-"}[r.get("success_from_tf")]
        lines.append(f"  {_fmt(r['seed']):>6}  {r['status']:<10}  {result:<8}  {tf:<7}  {_fmt(r.get('sim_s'), 2):>7}  "
                     f"{_fmt(r.get('wall_s'), 1):>7}  {_fmt(r.get('max_contact_force_N'), 1):>7}  "
                     f"{r.get('failure') or ''}")
        if r.get("status") in ("truncated", "unreadable"):
            lines.append(f"          {r.get('error')}")
    return "\n".join(lines)


# -- video and frames --------------------------------------------------------------


def camera_frames(log: EpisodeLog, camera: str | None = None) -> tuple[str, list[ImageRecord]]:
    """The camera stream with each decision overlay in place of the frame it annotates.

    An overlay at the same time as an image replaces it; one at a time with no
    image is inserted. Returns (camera, records in time order).
    """
    cameras = sorted({r.camera for r in [*log.images, *log.overlays]})
    if not cameras:
        raise McapReadError(f"{log.path}: no camera images in the log")
    if camera is None:
        camera = cameras[0]
    elif camera not in cameras:
        raise McapReadError(f"{log.path}: no images of camera {camera!r} (cameras in the log: {cameras})")
    by_t: dict[int, ImageRecord] = {}
    for r in log.images:
        if r.camera == camera:
            by_t.setdefault(round(r.t_s * 1e9), r)
    for r in log.overlays:
        if r.camera == camera:
            by_t[round(r.t_s * 1e9)] = r
    return camera, [by_t[k] for k in sorted(by_t)]


def _stream_fps(frames: list[ImageRecord]) -> float:
    dts = np.diff([f.t_s for f in frames])
    dts = dts[dts > 1e-6]
    return float(np.clip(1.0 / np.median(dts), 1.0, 60.0)) if len(dts) else 4.0


def write_video(path: str | Path, out_mp4: str | Path, camera: str | None = None,
                fps: float | None = None) -> dict[str, Any]:
    """Write a camera stream with overlays as an MP4 (OpenCV mp4v) and read it back.

    Args:
        path: episode file.
        out_mp4: video to write (its folder is created).
        camera: which camera (default: the first in the log).
        fps: frames per second (default: the stream's median rate, so time runs at sim speed).
    Returns:
        {"path", "camera", "frames", "frames_read_back", "fps", "width", "height"}.
    Raises:
        OutputError: OpenCV cannot write the file, or reads back a different frame count.
    """
    out = check_output_file(out_mp4, (".mp4",), what="--video")
    log = read_episode(path, decode_images=False)
    camera, frames = camera_frames(log, camera)
    fps = fps if fps is not None else _stream_fps(frames)
    first = frames[0].decode()
    h, w = first.shape[:2]
    writer = cv2.VideoWriter(str(out), cv2.VideoWriter_fourcc(*"mp4v"), fps, (w, h))
    if not writer.isOpened():
        raise OutputError(f"{out}: OpenCV cannot open an mp4v video writer here (check the folder and the .mp4 suffix)")
    try:
        for rec in frames:
            rgb = rec.decode()
            if rgb.shape[:2] != (h, w):
                rgb = cv2.resize(rgb, (w, h), interpolation=cv2.INTER_AREA)
            writer.write(cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    finally:
        writer.release()
    read_back = count_video_frames(out)
    if read_back != len(frames):
        raise OutputError(f"{out}: wrote {len(frames)} frames but OpenCV reads back {read_back}")
    return {"path": str(out), "camera": camera, "frames": len(frames), "frames_read_back": read_back,
            "fps": fps, "width": w, "height": h}


def count_video_frames(path: str | Path) -> int:
    """Frames OpenCV decodes from a video file (by reading them all)."""
    cap = cv2.VideoCapture(str(path))
    try:
        if not cap.isOpened():
            return 0
        n = 0
        while cap.grab():
            n += 1
        return n
    finally:
        cap.release()


def write_frames(path: str | Path, out_dir: str | Path, camera: str | None = None) -> dict[str, Any]:
    """Write the camera stream with overlays as PNGs ``<kind>_<index>_<t_ms>ms.png``.

    Returns:
        {"dir", "camera", "frames", "files"}.
    """
    out = check_output_folder(out_dir, what="--frames folder")
    log = read_episode(path, decode_images=False)
    camera, frames = camera_frames(log, camera)
    files = []
    for i, rec in enumerate(frames):
        f = out / f"{rec.kind}_{i:05d}_{round(rec.t_s * 1000):08d}ms.png"
        if not cv2.imwrite(str(f), cv2.cvtColor(rec.decode(), cv2.COLOR_RGB2BGR)):
            raise OutputError(f"{f}: OpenCV could not write the PNG")
        files.append(str(f))
    return {"dir": str(out), "camera": camera, "frames": len(files), "files": files}


__all__ = [
    "camera_frames", "success_from_log", "count_video_frames", "decision_timeline",
    "format_inspection", "inspect_episode", "inspect_path", "inspect_run", "write_frames", "write_video",
]
