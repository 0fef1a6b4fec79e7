"""Per-seed outcomes against the golden file: a refactor must change no outcome.

Runs the oracle and SEA Net (the checkpoint the golden file names) on the
golden file's seeds and prints every seed whose success, failure kind or
simulated time differs, then one line per run.

    python benchmarks/golden_outcomes.py                 # all 200 seeds (about 3 min with 2 workers)
    python benchmarks/golden_outcomes.py --workers 1     # the same outcomes from one process
    python benchmarks/golden_outcomes.py --first 10      # the CI test's seeds
    python benchmarks/golden_outcomes.py --write --reason "why"   # re-record (after an intended change)

The file's ``settings`` say how each run is made; ``rerecorded`` lists every seed
whose outcome was re-recorded, with the reason. Its ``cpu_capability`` names the
torch kernels (``ATEN_CPU_CAPABILITY``) the outcomes were recorded with: SEA Net's
float sums, and so its simulated times, differ between AVX2 and AVX-512 kernels.
This script and the test suite set it before torch is imported.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
GOLDEN = REPO / "tests" / "data" / "golden_outcomes.json"
CPU_CAPABILITY_ENV = "ATEN_CPU_CAPABILITY"


def pin_cpu_kernels() -> str:
    """Sets torch's kernel choice to the golden file's (before torch is imported; kept if already set)."""
    capability = json.loads(GOLDEN.read_text())["settings"]["cpu_capability"]
    os.environ.setdefault(CPU_CAPABILITY_ENV, capability)
    return os.environ[CPU_CAPABILITY_ENV]


def _check_cpu_kernels(expected: str) -> None:
    """Raises where this process's torch runs other kernels than the golden file was recorded with."""
    if "torch" in sys.modules and platform.machine() in ("x86_64", "AMD64"):
        used = sys.modules["torch"].backends.cpu.get_cpu_capability().lower()
        if used != expected:
            raise RuntimeError(f"torch runs {used} kernels, the golden outcomes were recorded with {expected}: set "
                               f"{CPU_CAPABILITY_ENV}={expected} before torch is imported")


def run_golden(name: str, first: int | None = None, workers: int = 2) -> tuple[dict, dict]:
    """(golden episodes, measured episodes) of one golden run: seed -> {success, failure_kind, sim_s}.

    The run is made from the file's own settings: its scene, the run's perception and checkpoint, no log;
    the policy pins its thread count itself, so ``workers`` changes no outcome."""
    from hsim.loop import RunConfig, run_episodes

    data = json.loads(GOLDEN.read_text())
    golden = data["runs"][name]
    seeds = sorted(int(s) for s in golden["episodes"])
    if first is not None:
        seeds = seeds[:first]
    checkpoint = None if golden["checkpoint"] is None else REPO / golden["checkpoint"]
    _check_cpu_kernels(data["settings"]["cpu_capability"])
    with tempfile.TemporaryDirectory() as out:
        config = RunConfig(scene=REPO / data["settings"]["scene"], perception=golden["perception"],
                           checkpoint=checkpoint, episodes=len(seeds), seed=seeds[0], out_dir=Path(out),
                           workers=min(workers, len(seeds)), log=False)
        summary = run_episodes(config, progress=False)
    got = {str(e["seed"]): {"success": e["success"], "failure_kind": e["failure_kind"], "sim_s": e["sim_s"]}
           for e in summary["episodes_list"]}
    want = {str(s): golden["episodes"][str(s)] for s in seeds}
    return want, got


def main() -> int:
    pin_cpu_kernels()
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--first", type=int, default=None, help="only the first N seeds of each run")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--write", action="store_true", help="write the measured outcomes into the golden file")
    ap.add_argument("--reason", default=None,
                    help="with --write: why the outcomes changed (recorded beside every changed seed; required)")
    args = ap.parse_args()
    if args.write and not args.reason:
        ap.error("--write needs --reason: every re-recorded seed is listed with why it changed")
    data = json.loads(GOLDEN.read_text())
    bad = 0
    for name in data["runs"]:
        want, got = run_golden(name, args.first, args.workers)
        diff = [s for s in want if want[s] != got.get(s)]
        for s in diff:
            print(f"{name} seed {s}: golden {want[s]}, now {got.get(s)}")
        print(f"{name}: {len(want) - len(diff)}/{len(want)} seeds identical "
              f"({sum(v['success'] for v in got.values())} successes, workers {args.workers})")
        bad += len(diff)
        if args.write:
            for s in diff:
                data.setdefault("rerecorded", []).append(
                    {"run": name, "seed": int(s), "was": want[s], "now": got[s], "reason": args.reason})
            data["runs"][name]["episodes"].update(got)
    if args.write:
        GOLDEN.write_text(json.dumps(data, indent=1) + "\n")
    print(f"{bad} differences")
    return 1 if bad and not args.write else 0


if __name__ == "__main__":
    sys.exit(main())
