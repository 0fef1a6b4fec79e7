"""The fault study: task success under each fault of ``hsim run --faults``, the oracle and SEA Net, paired seeds.

Every fault (:data:`hsim.world.faults.FAULTS`, each at its fixed level) is run on the
same seeds as the fault-free run, with the oracle and with the shipped SEA Net
checkpoint, so that each fault's loss is read seed by seed (``lost``: solved
without the fault, not with it; ``gained``: the reverse). Writes
``OUT/faults.json``, ``faults.md`` and ``faults.png`` (default OUT:
docs/results) and prints the table.

    python benchmarks/fault_study.py                          # 300 seeds from 10000 (about an hour on 2 cores)
    python benchmarks/fault_study.py --episodes 20 --out runs/faults_smoke
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
SCENE = REPO / "scenes" / "nut_assembly.xml"
NONE = "none"


def run_cell(perception: str, fault: str, args: argparse.Namespace, runs_dir: Path) -> dict[str, Any]:
    from hsim.loop import RunConfig, run_episodes

    config = RunConfig(scene=SCENE, perception=perception, episodes=args.episodes, seed=args.seed,
                       out_dir=runs_dir / f"{perception}_{fault}", workers=args.workers, log=False,
                       faults=() if fault == NONE else (fault,), overwrite=True)
    t0 = time.perf_counter()
    summary = run_episodes(config, progress=True)
    return {"summary": summary, "wall_s": time.perf_counter() - t0}


def main() -> int:
    from hsim.tools.evaluation import format_rate, paired, summary_rate
    from hsim.world.faults import FAULTS

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--episodes", type=int, default=300, help="paired seeds per cell (default 300)")
    ap.add_argument("--seed", type=int, default=10000, help="first seed (evaluation seeds start at 10000)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--faults", nargs="+", default=list(FAULTS), choices=list(FAULTS))
    ap.add_argument("--perceptions", nargs="+", default=["oracle", "seanet"], choices=["oracle", "seanet"])
    ap.add_argument("--out", type=Path, default=REPO / "docs" / "results", help="where faults.json/.md/.png go")
    ap.add_argument("--runs", type=Path, default=REPO / "runs" / "fault_study", help="the cells' run folders")
    args = ap.parse_args()

    rows: list[dict[str, Any]] = []
    base: dict[str, tuple[list[dict[str, Any]], float]] = {}  # perception -> fault-free (episodes, rate)
    for fault in [NONE, *args.faults]:
        row: dict[str, Any] = {"fault": fault, "levels": None if fault == NONE else {
            k: v for k, v in vars(FAULTS[fault]).items() if v != vars(type(FAULTS[fault])())[k]}}
        for perception in args.perceptions:
            cell = run_cell(perception, fault, args, args.runs)
            s = cell["summary"]
            eps = s["episodes_list"]
            r = {**summary_rate(s), "failures_by_kind": s["failures_by_kind"], "wall_s": round(cell["wall_s"], 1)}
            if fault == NONE:
                base[perception] = (eps, r["rate"])
            else:
                base_eps, base_rate = base[perception]
                p = paired(base_eps, eps)
                r["lost"], r["gained"] = p["only_first"], p["only_second"]
                r["change_points"] = 100.0 * (r["rate"] - base_rate)
            row[perception] = r
            print(f"{fault:<10} {perception:<7} {format_rate(r)}"
                  + (f"  {r['change_points']:+.1f} points (lost {r['lost']}, gained {r['gained']})"
                     if fault != NONE else "")
                  + (f"  failures: {r['failures_by_kind']}" if r["failures_by_kind"] else ""), flush=True)
        rows.append(row)
    result = {"scene": str(SCENE.relative_to(REPO)), "episodes": args.episodes,
              "seeds": [args.seed, args.seed + args.episodes - 1], "perceptions": args.perceptions, "rows": rows,
              "command": "python benchmarks/fault_study.py " + " ".join(sys.argv[1:])}
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "faults.json").write_text(json.dumps(result, indent=2))
    (args.out / "faults.md").write_text(format_table(result))
    from hsim.tools.plots import rate_bars

    rate_bars(args.out / "faults.png", [r["fault"] for r in rows],
              {p: [r.get(p) for r in rows] for p in args.perceptions},
              f"faults, {args.episodes} paired seeds per bar (seeds {args.seed}-)")
    print(format_table(result))
    return 0


def format_table(result: dict[str, Any]) -> str:
    from hsim.tools.evaluation import format_rate

    ps = result["perceptions"]
    lines = [f"Success under each fault of `hsim run --faults` on {result['scene']}, seeds "
             f"{result['seeds'][0]}-{result['seeds'][1]} (the same seeds in every cell); `{result['command']}`.", "",
             "| fault | " + " | ".join(f"{p} | {p} change (lost / gained)" for p in ps) + " | failures |",
             "|---|" + "---|---|" * len(ps) + "---|"]
    for r in result["rows"]:
        cells = []
        for p in ps:
            c = r[p]
            cells.append(format_rate(c))
            cells.append("-" if r["fault"] == NONE else f"{c['change_points']:+.1f} pts ({c['lost']} / {c['gained']})")
        fails = "; ".join(f"{p}: " + (", ".join(f"{k} {v}" for k, v in r[p]["failures_by_kind"].items()) or "-")
                          for p in ps)
        lines.append(f"| {r['fault']} | " + " | ".join(cells) + f" | {fails} |")
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    raise SystemExit(main())
