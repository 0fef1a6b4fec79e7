"""The soak: one long ``hsim run`` (logging on), watched from outside: crashes, memory of every process, disk.

Starts ``python -m hsim run`` as a child process and, every ``--every`` seconds,
reads the resident memory (``VmRSS`` in /proc) of it and of every process
under it (the worker processes, the log writer), and how many episodes
summary.json lists. At the end it prints:

- crashes: the run's exit code, episodes whose failure kind is ``crashed`` or
  ``worker_died``, and any ``Traceback`` on its stderr;
- per process: resident memory at the first sample after episode
  ``--from-episode`` (default 100) and at the last sample before the last
  episode finished (later ones are the shutdown's), and the growth between;
- disk: the MCAP bytes per episode (mean, max) and summary.json's size.

It writes ``OUT/soak.json`` (the samples too) and ``OUT/soak.png`` (memory
against episodes). The bar of the reliability issue: zero crashes, growth under
50 MB per process from episode 100 to 1000.

    python benchmarks/soak.py                                  # 1000 randomised episodes, 2 workers (~15 min)
    python benchmarks/soak.py --episodes 60 --from-episode 10 --out runs/soak_smoke
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]


def rss_mb(pid: int) -> float | None:
    """Resident memory of ``pid`` in MB (None once it is gone)."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    except (FileNotFoundError, ProcessLookupError, PermissionError):
        return None
    return None


def descendants(pid: int) -> list[int]:
    """Every living process under ``pid`` (from /proc's parent links)."""
    parent: dict[int, int] = {}
    for p in Path("/proc").iterdir():
        if not p.name.isdigit():
            continue
        try:
            stat = (p / "stat").read_text()
            parent[int(p.name)] = int(stat[stat.rindex(")") + 2:].split()[1])
        except (FileNotFoundError, ProcessLookupError, ValueError, IndexError, PermissionError):
            continue
    out, todo = [], [pid]
    while todo:
        q = todo.pop()
        kids = [c for c, pp in parent.items() if pp == q]
        out.extend(kids)
        todo.extend(kids)
    return out


def process_name(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")[:80].strip()
    except (FileNotFoundError, ProcessLookupError, PermissionError):
        return "?"


def finished_episodes(out_dir: Path) -> int:
    try:
        return len(json.loads((out_dir / "summary.json").read_text())["episodes_list"])
    except (FileNotFoundError, json.JSONDecodeError, KeyError):
        return 0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--episodes", type=int, default=1000)
    ap.add_argument("--seed", type=int, default=20000, help="first seed (default 20000: beyond the usual 10000s)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--perception", default="seanet")
    ap.add_argument("--no-randomize", action="store_true",
                    help="the scene as it is (default: --randomize, every episode its own light, surfaces, camera, "
                    "clutter and layout)")
    ap.add_argument("--every", type=float, default=5.0, help="seconds between memory samples")
    ap.add_argument("--from-episode", type=int, default=100, help="growth is measured from this episode to the end")
    ap.add_argument("--out", type=Path, default=REPO / "runs" / "soak", help="run folder (summary, MCAPs, soak.json)")
    args = ap.parse_args()

    run_dir = args.out / "run"
    cmd = [sys.executable, "-m", "hsim", "run", str(REPO / "scenes" / "nut_assembly.xml"), "--episodes",
           str(args.episodes), "--seed", str(args.seed), "--workers", str(args.workers), "--perception",
           args.perception, "--out", str(run_dir), "--overwrite", "--json"]
    if not args.no_randomize:
        cmd.append("--randomize")
    args.out.mkdir(parents=True, exist_ok=True)
    stderr_path = args.out / "stderr.txt"
    t0 = time.time()
    samples: list[dict[str, Any]] = []
    names: dict[int, str] = {}
    with open(stderr_path, "w") as err, open(args.out / "stdout.json", "w") as out:
        proc = subprocess.Popen(cmd, stdout=out, stderr=err, cwd=REPO, env={**os.environ, "MUJOCO_GL": "egl"})
        while proc.poll() is None:
            pids = [proc.pid, *descendants(proc.pid)]
            rss = {}
            for p in pids:
                r = rss_mb(p)
                if r is not None:
                    rss[p] = r
                    names.setdefault(p, process_name(p))
            done = finished_episodes(run_dir)
            samples.append({"t_s": round(time.time() - t0, 1), "episodes": done,
                            "rss_mb": {str(p): round(v, 1) for p, v in rss.items()}})
            print(f"\r{done}/{args.episodes} episodes, {len(rss)} processes, "
                  f"{sum(rss.values()):.0f} MB resident", end="", flush=True)
            time.sleep(args.every)
    print()
    wall = time.time() - t0
    summary = json.loads((run_dir / "summary.json").read_text())
    eps = summary["episodes_list"]
    crashed = [e["seed"] for e in eps if e["failure_kind"] in ("crashed", "worker_died")]
    tracebacks = stderr_path.read_text().count("Traceback")
    mcaps = [p.stat().st_size for p in run_dir.glob("episode_*.mcap")]

    per_process = []
    for pid in sorted({int(p) for s in samples for p in s["rss_mb"]}):
        # samples after the last episode finished are the shutdown's (a worker freeing its memory), not the run's
        series = [(s["episodes"], s["rss_mb"][str(pid)]) for s in samples
                  if str(pid) in s["rss_mb"] and s["episodes"] < args.episodes]
        if not series:
            continue
        late = [r for n, r in series if n >= args.from_episode]
        first = late[0] if late else None
        per_process.append({"pid": pid, "name": names.get(pid, "?"), "samples": len(series),
                            "rss_start_mb": series[0][1], "rss_at_from_episode_mb": first,
                            "rss_end_mb": series[-1][1], "rss_max_mb": max(r for _, r in series),
                            "growth_from_episode_mb": None if first is None else round(series[-1][1] - first, 1),
                            "episodes_seen": [series[0][0], series[-1][0]]})
    result = {
        "command": " ".join(cmd), "wall_s": round(wall, 1), "exit_code": proc.returncode,
        "episodes": len(eps), "episodes_requested": args.episodes, "successes": summary["successes"],
        "failures_by_kind": summary["failures_by_kind"], "crashed_or_worker_died": crashed,
        "tracebacks_on_stderr": tracebacks, "from_episode": args.from_episode, "processes": per_process,
        "disk": {"mcap_files": len(mcaps), "mcap_mean_kb": round(sum(mcaps) / max(1, len(mcaps)) / 1024, 1),
                 "mcap_max_kb": round(max(mcaps, default=0) / 1024, 1),
                 "mcap_total_mb": round(sum(mcaps) / 2 ** 20, 1),
                 "summary_json_kb": round((run_dir / "summary.json").stat().st_size / 1024, 1)},
        "samples": samples,
    }
    (args.out / "soak.json").write_text(json.dumps(result, indent=2))
    plot(args.out / "soak.png", result)

    print(f"{len(eps)}/{args.episodes} episodes in {wall / 60:.1f} min, exit code {proc.returncode}, "
          f"{summary['successes']} successes; crashes (crashed/worker_died): {len(crashed)}; "
          f"tracebacks on stderr: {tracebacks}")
    for p in per_process:
        g = p["growth_from_episode_mb"]
        print(f"  pid {p['pid']:>7}  {p['name'][:48]:<48}  RSS {p['rss_start_mb']:7.1f} -> {p['rss_end_mb']:7.1f} MB"
              f" (max {p['rss_max_mb']:.1f}); growth from episode {args.from_episode}: "
              + ("-" if g is None else f"{g:+.1f} MB"))
    d = result["disk"]
    print(f"  disk: {d['mcap_files']} MCAP files, {d['mcap_mean_kb']} KB per episode (max {d['mcap_max_kb']} KB), "
          f"{d['mcap_total_mb']} MB in all; summary.json {d['summary_json_kb']} KB")
    print(f"soak.json and soak.png in {args.out}")
    bad = proc.returncode != 0 or crashed or tracebacks
    return 1 if bad else 0


def plot(path: Path, result: dict[str, Any]) -> None:
    """Resident memory of each process against finished episodes."""
    import cv2
    import numpy as np

    W, H, left, right, top, bottom = 760, 420, 70, 30, 50, 55
    img = np.full((H, W, 3), 255, np.uint8)
    samples = result["samples"]
    n_max = max(1, result["episodes_requested"])
    top_mb = max([v for s in samples for v in s["rss_mb"].values()] or [1.0]) * 1.1
    colours = [(180, 119, 31), (14, 127, 255), (44, 160, 44), (40, 39, 214), (189, 103, 148), (75, 86, 140)]

    def P(n: float, mb: float) -> tuple[int, int]:
        return (int(left + (W - left - right) * n / n_max), int(H - bottom - (H - top - bottom) * mb / top_mb))

    cv2.line(img, P(0, 0), P(n_max, 0), (0, 0, 0), 1)
    cv2.line(img, P(0, 0), P(0, top_mb), (0, 0, 0), 1)
    for k in range(0, 6):
        mb = top_mb * k / 5
        cv2.putText(img, f"{mb:.0f}", (8, P(0, mb)[1] + 4), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 0, 0), 1)
        n = n_max * k / 5
        cv2.putText(img, f"{n:.0f}", (P(n, 0)[0] - 10, H - bottom + 18), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 0, 0), 1)
    cv2.putText(img, "resident memory [MB] per process against finished episodes", (left, 25),
                cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 1)
    cv2.putText(img, "episodes", (W // 2 - 30, H - 12), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 1)
    for i, proc in enumerate(result["processes"]):
        pts = [P(s["episodes"], s["rss_mb"][str(proc["pid"])]) for s in samples if str(proc["pid"]) in s["rss_mb"]]
        if len(pts) > 1:
            cv2.polylines(img, [np.array(pts, np.int32)], False, colours[i % len(colours)], 2, cv2.LINE_AA)
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), img)


if __name__ == "__main__":
    raise SystemExit(main())
