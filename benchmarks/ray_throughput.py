"""Episodes per minute: one process, two local worker processes, and two Ray workers on a local two-CPU instance.

    python benchmarks/ray_throughput.py [--episodes 120] [--blocks 3] [--seed 0] [--no-log] [--json]

One run measures, on this machine, the same oracle episodes (seeds SEED..SEED+N-1,
the nut assembly scene, MCAP logging on as ``hsim run`` does unless ``--no-log``)
three ways, through :func:`hsim.loop.run_episodes`:

1. ``--workers 1`` (one process; its log writer process on the second core);
2. ``--workers 2`` (:class:`hsim.loop.workers.WorkerPool`);
3. ``--ray --workers 2`` (:class:`hsim.loop.ray_pool.RayPool` on a local Ray instance
   of 2 CPUs, started by the run: each MCAP file goes through Ray's object store
   to the driver).

Steady state: in a run of W workers the first W episodes to finish are the warm-up;
the steady episodes are the rest, and their time runs from the W-th finish to the
last. Start-up is reported apart, per worker: the time from the run's call to the
start of that worker's first episode (process or actor start, imports, scene,
renderer, policy; for Ray also ``ray.init``).

Interleaved blocks: this machine's speed drifts by several per cent from one
minute to the next (other work on the host), which a one-after-the-other
measurement would charge to whichever setting ran in the slow minutes. So each
setting's N episodes run as ``--blocks`` B runs of N/B seeds, and the settings
take turns block by block (1, 2, Ray, 1, 2, Ray, ...), every setting running the
same seeds. A setting's rate is its steady episodes over its steady time, summed
over its blocks, in episodes per minute; each block's rate is printed too.
Ray's overhead is 1 - (Ray's rate / the two processes' rate); the issue's target
is under 10 %. The per-seed outcomes of the three must agree, and the script
checks it.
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
    """One run of ``episodes`` seeds from ``seed``: its steady episodes and time, start-ups and outcomes."""
    from hsim.loop import RunConfig, run_episodes
    from hsim.loop.ray_cluster import RayConfig

    config = RunConfig(scene=SCENE, perception="oracle", episodes=episodes, seed=seed, workers=workers, log=log,
                       out_dir=out / f"{name}-{seed}".replace(" ", "_").replace(",", ""), overwrite=True,
                       ray=RayConfig() if ray else None)
    finished: list[tuple[float, dict]] = []
    t0 = time.perf_counter()
    summary = run_episodes(config, progress=False, on_episode=lambda e: finished.append((time.perf_counter(), e)),
                           on_note=None)
    times = [t - t0 for t, _ in finished]
    w = workers
    return {"total_s": time.perf_counter() - t0, "steady_episodes": max(0, episodes - w),
            "steady_s": max(0.0, times[-1] - times[w - 1]),
            "startup_s": [t - t0 - e["wall_s"] for t, e in finished[:w]],  # each worker's first episode began here
            "wall_s": [e["wall_s"] for _, e in finished],
            "mcap_mb": [Path(e["mcap"]).stat().st_size / 1e6 for _, e in finished if e.get("mcap")],
            "outcomes": {e["seed"]: [e["success"], e["failure_kind"], e["sim_s"]] for e in summary["episodes_list"]}}


def combine(name: str, workers: int, blocks: list[dict]) -> dict:
    """A setting's figures over its blocks."""
    steady_n = sum(b["steady_episodes"] for b in blocks)
    steady_s = sum(b["steady_s"] for b in blocks)
    walls = [x for b in blocks for x in b["wall_s"]]
    mcap = [x for b in blocks for x in b["mcap_mb"]]
    return {"setting": name, "workers": workers, "episodes": len(walls), "blocks": len(blocks),
            "total_s": round(sum(b["total_s"] for b in blocks), 2),
            "steady_eps_per_min": round(steady_n / steady_s * 60.0, 2) if steady_s > 0 else None,
            "block_eps_per_min": [round(b["steady_episodes"] / b["steady_s"] * 60.0, 1) if b["steady_s"] > 0 else None
                                  for b in blocks],
            "startup_per_worker_s": [round(s, 2) for b in blocks for s in sorted(b["startup_s"])],
            "episode_wall_mean_s": round(sum(walls) / len(walls), 3),
            "mcap_mean_mb": round(sum(mcap) / len(mcap), 2) if mcap else None,
            "outcomes": {k: v for b in blocks for k, v in b["outcomes"].items()}}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--episodes", type=int, default=120, help="episodes per setting (default 120)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--blocks", type=int, default=3, help="runs per setting, taking turns (default 3)")
    ap.add_argument("--no-log", action="store_true", help="no MCAP files (--no-log)")
    ap.add_argument("--out", type=Path, default=None, help="run folders (default: a temporary folder)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    per_block = args.episodes // max(1, args.blocks)
    if args.blocks < 1 or per_block < 3:
        ap.error("--blocks must be >= 1 with --episodes / --blocks >= 3 (two warm-up episodes and a steady state)")
    settings = [("workers 1", 1, False), ("workers 2", 2, False), ("ray, 2 CPUs", 2, True)]
    runs: dict[str, list[dict]] = {name: [] for name, _, _ in settings}
    with tempfile.TemporaryDirectory(prefix="hsim-ray-bench-") as tmp:
        out = args.out or Path(tmp)
        for b in range(args.blocks):
            for name, workers, ray in settings:
                runs[name].append(measure(name, per_block, args.seed + b * per_block, workers, ray,
                                          not args.no_log, out))
    rows = [combine(name, workers, runs[name]) for name, workers, _ in settings]
    same = rows[0]["outcomes"] == rows[1]["outcomes"] == rows[2]["outcomes"]
    two, ray = rows[1]["steady_eps_per_min"], rows[2]["steady_eps_per_min"]
    overhead = None if not (two and ray) else round(100.0 * (1.0 - ray / two), 1)
    result = {"episodes_per_setting": per_block * args.blocks, "blocks": args.blocks, "log": not args.no_log,
              "cpus": os.cpu_count(),
              "rows": [{k: v for k, v in r.items() if k != "outcomes"} for r in rows],
              "ray_overhead_vs_workers_2_pct": overhead, "outcomes_identical": same}
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        print(f"{per_block * args.blocks} oracle episodes per setting in {args.blocks} interleaved blocks, "
              f"logging {'on' if not args.no_log else 'off'}, {os.cpu_count()} CPUs")
        print(f"{'setting':<14} {'eps/min (steady)':>17} {'per block':>26} {'start-up s (mean)':>18} "
              f"{'episode wall s':>15} {'MCAP MB':>8} {'total s':>8}")
        for r in result["rows"]:
            startup = sum(r["startup_per_worker_s"]) / len(r["startup_per_worker_s"])
            print(f"{r['setting']:<14} {r['steady_eps_per_min'] or '-':>17} "
                  f"{', '.join(str(x) for x in r['block_eps_per_min']):>26} {startup:>18.1f} "
                  f"{r['episode_wall_mean_s']:>15} {r['mcap_mean_mb'] or '-':>8} {r['total_s']:>8}")
        print(f"Ray's overhead over --workers 2 (steady state): {overhead} % (target < 10 %); "
              f"per-seed outcomes identical: {same}")
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
