"""Episodes per minute: one process, two local worker processes, and two Ray workers on a local two-CPU instance.

    python benchmarks/ray_throughput.py [--episodes 100] [--seed 0] [--no-log] [--json]

One run measures, on this machine, the same oracle episodes (seeds SEED..SEED+N-1,
the nut assembly scene, MCAP logging on as ``hsim run`` does unless ``--no-log``)
three ways, through :func:`hsim.loop.run_episodes`:

1. ``--workers 1`` (one process; its log writer process on the second core);
2. ``--workers 2`` (:class:`hsim.loop.workers.WorkerPool`);
3. ``--ray --workers 2`` (:class:`hsim.loop.ray_pool.RayPool` on a local Ray instance
   of 2 CPUs, started by the run: each MCAP file goes through Ray's object store
   to the driver).

Steady state: with W workers, the first W episodes to finish are the warm-up; the
rate is (N - W) episodes over the time from the W-th finish to the last, in
episodes per minute. Start-up is reported apart, per worker: the time from the
run's call to the start of that worker's first episode (process or actor start,
imports, scene, renderer, policy; for Ray also ``ray.init``). Ray's overhead is
1 - (Ray's rate / the two processes' rate); the issue's target is under 10 %.
The per-seed outcomes of the three must agree, and the script checks it.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
SCENE = REPO / "scenes" / "nut_assembly.xml"


def measure(name: str, episodes: int, seed: int, workers: int, ray: bool, log: bool, out: Path) -> dict:
    from hsim.loop import RunConfig, run_episodes
    from hsim.loop.ray_cluster import RayConfig

    config = RunConfig(scene=SCENE, perception="oracle", episodes=episodes, seed=seed, workers=workers, log=log,
                       out_dir=out / name, overwrite=True, ray=RayConfig() if ray else None)
    finished: list[tuple[float, dict]] = []
    t0 = time.perf_counter()
    summary = run_episodes(config, progress=False, on_episode=lambda e: finished.append((time.perf_counter(), e)),
                           on_note=None)
    total_s = time.perf_counter() - t0
    times = [t - t0 for t, _ in finished]
    w = workers
    steady = (episodes - w) / (times[-1] - times[w - 1]) * 60.0 if episodes > w and times[-1] > times[w - 1] else None
    starts = [t - t0 - e["wall_s"] for t, e in finished[:w]]  # each worker's first episode began here
    mcap_mb = [Path(e["mcap"]).stat().st_size / 1e6 for _, e in finished if e.get("mcap")]
    return {"setting": name, "workers": w, "episodes": episodes, "total_s": round(total_s, 2),
            "steady_eps_per_min": None if steady is None else round(steady, 2),
            "startup_per_worker_s": [round(s, 2) for s in sorted(starts)],
            "episode_wall_mean_s": round(sum(e["wall_s"] for _, e in finished) / len(finished), 3),
            "mcap_mean_mb": round(sum(mcap_mb) / len(mcap_mb), 2) if mcap_mb else None,
            "outcomes": {e["seed"]: [e["success"], e["failure_kind"], e["sim_s"]] for e in summary["episodes_list"]}}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--episodes", type=int, default=100, help="episodes per setting (default 100)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--no-log", action="store_true", help="no MCAP files (--no-log)")
    ap.add_argument("--out", type=Path, default=None, help="run folders (default: a temporary folder)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    if args.episodes < 3:
        ap.error("--episodes must be >= 3 (two warm-up episodes and a steady state)")
    with tempfile.TemporaryDirectory(prefix="hsim-ray-bench-") as tmp:
        out = args.out or Path(tmp)
        rows = [measure("workers 1", args.episodes, args.seed, 1, False, not args.no_log, out),
                measure("workers 2", args.episodes, args.seed, 2, False, not args.no_log, out),
                measure("ray, 2 CPUs", args.episodes, args.seed, 2, True, not args.no_log, out)]
    same = rows[0]["outcomes"] == rows[1]["outcomes"] == rows[2]["outcomes"]
    two, ray = rows[1]["steady_eps_per_min"], rows[2]["steady_eps_per_min"]
    overhead = None if not (two and ray) else round(100.0 * (1.0 - ray / two), 1)
    result = {"episodes_per_setting": args.episodes, "log": not args.no_log, "cpus": os.cpu_count(),
              "rows": [{k: v for k, v in r.items() if k != "outcomes"} for r in rows],
              "ray_overhead_vs_workers_2_pct": overhead, "outcomes_identical": same}
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        print(f"{args.episodes} oracle episodes per setting, logging {'on' if not args.no_log else 'off'}, "
              f"{os.cpu_count()} CPUs")
        print(f"{'setting':<14} {'eps/min (steady)':>17} {'start-up per worker s':>24} {'episode wall s':>15} "
              f"{'MCAP MB':>8} {'total s':>8}")
        for r in result["rows"]:
            print(f"{r['setting']:<14} {r['steady_eps_per_min'] or '-':>17} "
                  f"{', '.join(f'{s:.1f}' for s in r['startup_per_worker_s']):>24} {r['episode_wall_mean_s']:>15} "
                  f"{r['mcap_mean_mb'] or '-':>8} {r['total_s']:>8}")
        print(f"Ray's overhead over --workers 2 (steady state): {overhead} % (target < 10 %); "
              f"per-seed outcomes identical: {same}")
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
