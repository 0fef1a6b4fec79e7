"""``hsim report RUN_DIR``: one self-contained HTML page of a run (images inlined as base64 PNG).

What it shows:

- the success rate with its 95% Wilson interval, and the failures by kind;
- the per-decision latency distribution (render, inference, back-projection, IK; from summary.json's
  ``decision_latency_ms_each``; a run written before it existed shows its per-episode means);
- for each failed episode: its last decision frame with the chosen pixels (red circles) and the ground
  truth (green crosses: the keypoints' world positions from the log's ``/tf`` projected through the log's
  calibration), its failure, and the ``hsim inspect`` command that opens it;
- where the folder holds a robustness run (``robustness.json``, :mod:`hsim.tools.robustness`) or a data-efficiency
  run (``data_efficiency.json``, ``benchmarks/data_efficiency.py``): its table and its plot.

Everything comes from the run folder: summary.json, the episode MCAP files, the scene's task file.
"""

from __future__ import annotations

import base64
import html
import json
import shlex
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import mujoco
import numpy as np

from hsim.errors import HsimError, McapReadError, NotARunFolder
from hsim.tools.evaluation import wilson_interval
from hsim.failures import count_by_kind
from hsim.tools.inspect_log import SUMMARY_FILE, read_summary
from hsim.outputs import check_output_file
from hsim.policies.registry import REFERENCE_PERCEPTION as REF

ROBUSTNESS_FILE = "robustness.json"
DATA_EFFICIENCY_FILE = "data_efficiency.json"
REPORT_FILE = "report.html"
LATENCY_PARTS = ("render", "infer", "back_project", "ik")
FRAME_SCALE = 3  # decision frames are drawn this many times their logged size
CHOSEN_BGR = (40, 40, 230)
TRUTH_BGR = (40, 200, 40)


@dataclass(frozen=True)
class ReportRequest:
    """What ``hsim report`` reads and writes.

    Attributes:
        run_dir: a run folder (hsim run --out DIR), or a folder with a robustness.json or data_efficiency.json.
        out: the HTML file (default: RUN_DIR/report.html).
    """

    run_dir: Path = field(metadata={"positional": True})
    out: Path | None = field(default=None, metadata={"metavar": "report.html"})

    def __post_init__(self) -> None:
        object.__setattr__(self, "run_dir", Path(self.run_dir))
        if self.out is not None:
            object.__setattr__(self, "out", Path(self.out))

    @property
    def out_path(self) -> Path:
        return self.out if self.out is not None else self.run_dir / REPORT_FILE


# -- small pure pieces --------------------------------------------------------------------


def png_data_uri(bgr: np.ndarray) -> str:
    """``data:image/png;base64,...`` of a (H, W, 3) uint8 BGR image."""
    ok, buf = cv2.imencode(".png", bgr)
    if not ok:
        raise ValueError(f"OpenCV could not encode a {bgr.shape} image as PNG")
    return "data:image/png;base64," + base64.b64encode(buf.tobytes()).decode("ascii")


def keypoint_offsets_body(model: mujoco.MjModel, task: Any) -> list[tuple[str, np.ndarray]]:
    """Each task keypoint as (its body's name, its position in that body's frame, metres), from the model's
    reference pose (a keypoint is fixed to its body)."""
    from hsim.world.truth import keypoints_world

    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    points = keypoints_world(model, data, task)
    out = []
    for kp, p in zip(task.keypoints, points):
        bid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, kp.body)
        R = data.xmat[bid].reshape(3, 3)
        out.append((kp.body, R.T @ (p - data.xpos[bid])))
    return out


def keypoints_from_poses(offsets: list[tuple[str, np.ndarray]], poses: dict[str, Any]) -> np.ndarray:
    """(K, 3) world keypoints from logged body poses (``/tf``); NaN rows where a body is not logged."""
    out = np.full((len(offsets), 3), np.nan)
    for i, (body, p_body) in enumerate(offsets):
        if body in poses:
            T = poses[body].matrix()
            out[i] = T[:3, :3] @ p_body + T[:3, 3]
    return out


def draw_decision_frame(rgb: np.ndarray, chosen_uv: np.ndarray, truth_uv: np.ndarray, labels: list[str]) -> np.ndarray:
    """The decision frame (RGB), enlarged, with the chosen pixels (red circles) and the truth (green crosses); BGR."""
    s = FRAME_SCALE
    img = cv2.resize(cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), None, fx=s, fy=s, interpolation=cv2.INTER_NEAREST)

    def at(uv: np.ndarray) -> tuple[int, int]:  # pixel centre (u, v) -> the enlarged image's pixel
        return int(round((uv[0] + 0.5) * s - 0.5)), int(round((uv[1] + 0.5) * s - 0.5))

    for uv in truth_uv:
        if np.all(np.isfinite(uv)):
            cv2.drawMarker(img, at(uv), TRUTH_BGR, cv2.MARKER_CROSS, 14, 2, cv2.LINE_AA)
    for uv, name in zip(chosen_uv, labels):
        if np.all(np.isfinite(uv)):
            c = at(uv)
            cv2.circle(img, c, 9, CHOSEN_BGR, 2, cv2.LINE_AA)
            cv2.putText(img, name, (c[0] + 11, c[1] - 8), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 0, 0), 3, cv2.LINE_AA)
            cv2.putText(img, name, (c[0] + 11, c[1] - 8), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (255, 255, 255), 1, cv2.LINE_AA)
    return img


def latency_plot(per_decision_ms: list[dict[str, float]]) -> np.ndarray:
    """Histogram of the decisions' total latency (ms) with each part's median marked; BGR image."""
    W, H, left, right, top, bottom = 760, 320, 60, 20, 40, 50
    img = np.full((H, W, 3), 255, np.uint8)
    totals = np.array([sum(d.get(k, 0.0) for k in LATENCY_PARTS) for d in per_decision_ms], dtype=float)
    if totals.size == 0:
        cv2.putText(img, "no decisions", (left, H // 2), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (0, 0, 0), 1, cv2.LINE_AA)
        return img
    hi = float(np.percentile(totals, 99.5)) * 1.05 + 1e-6
    bins = np.linspace(0.0, hi, 31)
    counts, _ = np.histogram(np.clip(totals, 0.0, hi), bins)
    peak = max(1, int(counts.max()))
    x = lambda v: int(round(left + (W - left - right) * v / hi))  # noqa: E731
    y = lambda c: int(round(H - bottom - (H - top - bottom) * c / peak))  # noqa: E731
    for c, a, b in zip(counts, bins[:-1], bins[1:]):
        cv2.rectangle(img, (x(a) + 1, y(c)), (x(b) - 1, H - bottom), (200, 140, 60), -1)
    cv2.line(img, (left, H - bottom), (W - right, H - bottom), (0, 0, 0), 1)
    for t in np.linspace(0.0, hi, 6):
        cv2.putText(img, f"{t:.0f}", (x(t) - 10, H - bottom + 18), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 0, 0), 1, cv2.LINE_AA)
    cv2.putText(img, "decision latency, ms (render + infer + back-projection + IK)", (left, H - 12),
                cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 1, cv2.LINE_AA)
    cv2.putText(img, f"{totals.size} decisions, max {peak} per bin; median {np.median(totals):.1f} ms",
                (left, 24), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 1, cv2.LINE_AA)
    med = float(np.median(totals))
    cv2.line(img, (x(med), top), (x(med), H - bottom), (40, 40, 200), 2)
    return img


def _cell(x: Any) -> str:
    return html.escape("-" if x is None else str(x))


def _table(header: list[str], rows: list[list[Any]]) -> str:
    head = "".join(f"<th>{html.escape(h)}</th>" for h in header)
    body = "".join("<tr>" + "".join(f"<td>{_cell(c)}</td>" for c in row) + "</tr>" for row in rows)
    return f"<table><tr>{head}</tr>{body}</table>"


def _rate(r: dict[str, Any] | None) -> str:
    if not r or not r.get("episodes"):
        return "-"
    lo, hi = r["ci95"]
    return f"{r['successes']}/{r['episodes']} ({100 * lo:.1f}-{100 * hi:.1f})"


# -- the report's sections ------------------------------------------------------------------


def _episode_path(run_dir: Path, entry: dict[str, Any]) -> Path | None:
    """Where a summary entry's MCAP file is now (as recorded, or by its name in the run folder)."""
    recorded = entry.get("mcap")
    candidates = [Path(recorded)] if recorded else []
    candidates.append(run_dir / f"episode_{entry.get('seed')}.mcap")
    if recorded:
        candidates.append(run_dir / Path(recorded).name)
    return next((p for p in candidates if p.is_file()), None)


class _Truth:
    """Ground-truth keypoints of logged episodes: the task's keypoints as offsets in their bodies' frames."""

    def __init__(self) -> None:
        self._by_scene: dict[str, tuple[Any, list[tuple[str, np.ndarray]]] | None] = {}

    def of(self, scene: str | None) -> tuple[Any, list[tuple[str, np.ndarray]]] | None:
        if not scene:
            return None
        if scene not in self._by_scene:
            try:
                from hsim.scene import load

                s = load(Path(scene))
                self._by_scene[scene] = (s.task, keypoint_offsets_body(s.model, s.task))
            except (HsimError, OSError, ValueError):
                self._by_scene[scene] = None
        return self._by_scene[scene]


def failed_episode_section(run_dir: Path, entry: dict[str, Any], scene: str | None, truth: _Truth) -> str:
    """One failed episode: its failure, its last decision frame drawn, and the command that opens its log."""
    from hsim.log.reader import read_episode
    from perception.geometry.camera import project

    seed = entry.get("seed")
    head = (f'<div class="episode" id="episode-{_cell(seed)}"><h3>seed {_cell(seed)}: {_cell(entry.get("failure_kind"))}'
            f'</h3><p>{_cell(entry.get("failure"))}</p><p>sim {_cell(entry.get("sim_s"))} s, '
            f'{_cell((entry.get("stats") or {}).get("decisions"))} decisions</p>')
    path = _episode_path(run_dir, entry)
    if path is None:
        return head + "<p><em>no episode log (the run was made with --no-log, or the file was moved)</em></p></div>"
    command = f"python -m hsim inspect {shlex.quote(str(path))}"
    head += f"<p><code>{html.escape(command)}</code></p>"
    try:
        log = read_episode(path, decode_images=False, allow_truncated=True)
    except McapReadError as exc:
        return head + f"<p><em>unreadable log: {html.escape(str(exc))}</em></p></div>"
    if not log.decisions:
        return head + "<p><em>the episode ended before its first decision</em></p></div>"
    dec = log.decisions[-1]
    m = dec.message
    frame = next((r for r in log.images if r.camera == m.camera and abs(r.t_s - dec.t_s) < 1e-9), None)
    if frame is None:
        return head + f"<p><em>no frame of {html.escape(m.camera)} at the last decision</em></p></div>"
    rgb = frame.decode()
    chosen = np.array([[np.nan if c is None else c for c in uv] for uv in m.pixels_uv], dtype=float).reshape(-1, 2)
    truth_uv = np.full_like(chosen, np.nan)
    known = truth.of(scene or (log.outcome.scene if log.outcome else None))
    cal = next((c for c in log.calibrations if c.camera == m.camera and c.T_world_cam is not None), None)
    tfs = [r for r in log.transforms if len(r.poses) > 1 and r.t_s <= dec.t_s + 1e-9] or log.transforms
    if known is not None and cal is not None and tfs and m.labels:
        task, offsets = known
        poses = min(tfs, key=lambda r: abs(r.t_s - dec.t_s)).poses
        world = keypoints_from_poses(offsets, poses)
        idx = [task.keypoint_index(k) for k in m.labels]
        uv, _ = project(world[idx], cal.K, cal.T_world_cam)
        truth_uv = uv
    err = np.linalg.norm(chosen - truth_uv, axis=1)
    rows = [[name, np.round(c, 1).tolist(), np.round(t, 1).tolist(), "-" if not np.isfinite(e) else f"{e:.1f}"]
            for name, c, t, e in zip(m.labels, chosen, truth_uv, err)]
    img = draw_decision_frame(rgb, chosen, truth_uv, list(m.labels))
    return (head + f"<p>last decision at t = {dec.t_s:.2f} s: <b>{html.escape(m.sub_task)}</b> "
            f"(confidence {m.confidence:.2f})</p>"
            f'<img class="frame" alt="seed {_cell(seed)} last decision" src="{png_data_uri(img)}">'
            + _table(["keypoint", "chosen (u, v) px", "truth (u, v) px", "error px"], rows) + "</div>")


def latency_section(entries: list[dict[str, Any]]) -> str:
    each = [d for e in entries for d in (e.get("stats") or {}).get("decision_latency_ms_each") or []]
    note = ""
    if not each:  # a run from before per-decision figures: each episode's mean decision
        each = [e["stats"]["decision_latency_ms"] for e in entries
                if (e.get("stats") or {}).get("decision_latency_ms")]
        note = "<p><em>this run records only each episode's mean decision latency: the plot shows those means</em></p>"
    rows = []
    for part in LATENCY_PARTS:
        v = np.array([d[part] for d in each if part in d], dtype=float)
        if v.size:
            rows.append([part, v.size, f"{np.median(v):.1f}", f"{np.percentile(v, 95):.1f}", f"{v.max():.1f}"])
    return ("<h2>Decision latency</h2>" + note + f'<img class="plot" alt="latency" src="{png_data_uri(latency_plot(each))}">'
            + _table(["part", "decisions", "median ms", "p95 ms", "max ms"], rows))


def _plot_uri(png: Path | None, draw: Any) -> str:
    """The plot beside a table (its PNG, or one drawn now into a temporary file)."""
    if png is not None and png.is_file():
        img = cv2.imread(str(png))
        if img is not None:
            return png_data_uri(img)
    with tempfile.TemporaryDirectory() as tmp:
        img = cv2.imread(str(draw(Path(tmp) / "plot.png")))
    return png_data_uri(img)


def robustness_section(path: Path) -> str:
    from hsim.tools.plots import robustness_plot

    result = json.loads(path.read_text())
    names = [result["perception"]] + ([REF] if any(REF in r for r in result["rows"]) else [])
    rows = [[r["variant"], *(_rate(r.get(n)) for n in names),
             ", ".join(f"{k} {v}" for k, v in (r.get(result["perception"]) or {}).get("failures_by_kind", {}).items())
             or "-"] for r in result["rows"]]
    uri = _plot_uri(path.with_name("robustness.png"), lambda p: robustness_plot(p, result))
    return ("<h2>Robustness</h2>" + f"<p>{_cell(result.get('episodes'))} episodes per variant, seeds "
            f"{_cell(result.get('seeds'))}, checkpoint {_cell(result.get('checkpoint'))}</p>"
            + _table(["variant", *names, "failures"], rows) + f'<img class="plot" alt="robustness" src="{uri}">')


def data_efficiency_section(path: Path) -> str:
    from hsim.tools.plots import curves

    result = json.loads(path.read_text())
    counts = result["counts"]
    out = "<h2>Data efficiency</h2>" + f"<p>seeds {_cell(result.get('seeds'))}, demonstrations {_cell(result.get('demos'))}</p>"
    for key, rows in result["rows"].items():
        models = [m for m in rows if m != REF]
        table = [[n, *(_rate(rows[m].get(str(n))) for m in models), _rate(rows.get(REF))] for n in counts]
        series = {m: [rows[m].get(str(n)) for n in counts] for m in models}
        if REF in rows:
            series[REF] = [rows[REF]] * len(counts)
        uri = _plot_uri(path.with_name(f"data_efficiency_{key}.png"),
                        lambda p, s=series, k=key: curves(p, counts, s, f"success against demonstrations ({k})",
                                                          "demonstrations (log scale)"))
        out += (f"<h3>{html.escape(key)}</h3>" + _table(["demonstrations", *models, REF], table)
                + f'<img class="plot" alt="data efficiency {html.escape(key)}" src="{uri}">')
    return out


_STYLE = """body{font-family:sans-serif;margin:2em;max-width:1100px}table{border-collapse:collapse;margin:0.5em 0}
td,th{border:1px solid #bbb;padding:3px 8px;font-size:13px}th{background:#eee}.episode{border-top:1px solid #ccc;
margin-top:1em}img.frame{image-rendering:pixelated;border:1px solid #888}code{background:#f4f4f4;padding:2px 4px}"""


def build_report(req: ReportRequest) -> dict[str, Any]:
    """Write the report; returns what it holds (path, episodes, failed seeds, seconds)."""
    t0 = time.perf_counter()
    run_dir = req.run_dir
    if not run_dir.is_dir():
        raise NotARunFolder(f"{run_dir}: no such folder (point at a folder written by 'hsim run --out DIR')")
    check_output_file(req.out_path, (".html", ".htm"), what="--out")
    summary = read_summary(run_dir)
    extras = [p for p in (run_dir / ROBUSTNESS_FILE, run_dir / DATA_EFFICIENCY_FILE) if p.is_file()]
    if summary is None and not extras:
        raise NotARunFolder(f"{run_dir}: no {SUMMARY_FILE} (nor {ROBUSTNESS_FILE} / {DATA_EFFICIENCY_FILE}): not a run "
                            f"folder (point at a folder written by 'hsim run --out DIR')")
    parts: list[str] = []
    failed: list[int] = []
    entries: list[dict[str, Any]] = []
    title = f"hsim report: {run_dir}"
    if summary is not None:
        entries = summary.get("episodes_list")
        if not isinstance(entries, list) or not all(isinstance(e, dict) and "seed" in e and "success" in e
                                                    for e in entries):
            raise McapReadError(f"{run_dir / SUMMARY_FILE}: its episodes_list is not a list of episodes with a seed "
                                f"and a success; re-run the episodes")
        n = len(entries)
        k = sum(bool(e["success"]) for e in entries)
        lo, hi = wilson_interval(k, n)
        kinds = count_by_kind([e.get("failure_kind") for e in entries if not e["success"]])
        parts.append(f"<h2>Success</h2><p class=\"rate\"><b>{k}/{n}</b> succeeded"
                     + (f" ({100 * k / n:.1f}%, 95% Wilson interval {100 * lo:.1f}-{100 * hi:.1f}%)" if n else "")
                     + f" with {_cell(summary.get('perception'))} perception on {_cell(summary.get('scene'))}"
                     + (" <b>(interrupted run)</b>" if summary.get("interrupted") else "") + "</p>")
        parts.append("<h2>Failures by kind</h2>" + (_table(["kind", "episodes"], sorted(kinds.items())) if kinds
                                                    else "<p>none</p>"))
        parts.append(latency_section(entries))
        truth = _Truth()
        scene = summary.get("scene")
        episodes = []
        for e in sorted(entries, key=lambda e: e["seed"]):
            if not e["success"]:
                failed.append(int(e["seed"]))
                episodes.append(failed_episode_section(run_dir, e, scene, truth))
        parts.append(f"<h2>Failed episodes ({len(failed)})</h2>" + ("".join(episodes) or "<p>none</p>"))
    for p in extras:
        try:
            parts.append(robustness_section(p) if p.name == ROBUSTNESS_FILE else data_efficiency_section(p))
        except (ValueError, KeyError, TypeError, IndexError, AttributeError) as exc:
            raise McapReadError(f"{p}: unreadable ({type(exc).__name__}: {exc}); re-run it") from None
    page = (f"<!DOCTYPE html><html><head><meta charset=\"utf-8\"><title>{html.escape(title)}</title>"
            f"<style>{_STYLE}</style></head><body><h1>{html.escape(title)}</h1>" + "".join(parts) + "</body></html>")
    out = req.out_path
    tmp = out.with_name(out.name + ".tmp")
    tmp.write_text(page, encoding="utf-8")
    tmp.replace(out)
    return {"path": str(out), "episodes": len(entries), "failed_seeds": failed,
            "sections": [s for s, ok in (("robustness", any(p.name == ROBUSTNESS_FILE for p in extras)),
                                         ("data_efficiency", any(p.name == DATA_EFFICIENCY_FILE for p in extras))) if ok],
            "bytes": out.stat().st_size, "seconds": round(time.perf_counter() - t0, 3)}


__all__ = ["ReportRequest", "build_report", "draw_decision_frame", "keypoints_from_poses", "latency_plot",
           "png_data_uri", "keypoint_offsets_body"]
