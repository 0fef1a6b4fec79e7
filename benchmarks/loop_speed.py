"""Wall time per simulated second: hsim's closed loop vs robosuite's own env vs bare physics.

    python benchmarks/loop_speed.py [--episodes 3] [--robosuite-steps 200]

One run measures, on this machine:

1. bare physics: ``mj_step`` on the nut assembly model, no rendering
   (the real-time factor the loop cannot beat), once up front and again
   beside each seed's episodes (``..._paired_median_pct``: the loop's
   overhead seed by seed, the median; robust to a machine whose speed drifts);
2. robosuite's NutAssembly env stepped at 20 Hz with a 128x128 RGB-D
   ``agentview`` observation, the way a robosuite user closes a vision loop,
   and the same env with no camera at all (zero actions; the cost is the
   env's stepping, not the policy);
3. ``hsim run --perception oracle`` episodes (rendering only at decisions),
   with MCAP logging off, on in-process, and on through the writer process
   (:mod:`hsim.log.process`, the default of a one-worker run). Wall time is
   the episodes' own; CPU time is the whole run's, writer process included,
   so the cost moved to the second core is shown, not hidden.

and prints wall seconds per simulated second for each and the ratios.
"""

from __future__ import annotations

import argparse
import contextlib
import functools
import io
import json
import os
import resource
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

REPO = Path(__file__).resolve().parents[1]
SCENE = REPO / "scenes" / "nut_assembly.xml"


@functools.cache
def _bare_scene():  # noqa: ANN202 - hsim.scene.Scene, loaded once for every bare-physics timing
    from hsim.scene import load

    return load(SCENE)


def bare_physics(sim_s: float = 20.0) -> float:
    import mujoco

    scene = _bare_scene()
    data = mujoco.MjData(scene.model)
    scene.reset(data, 0)
    n = int(sim_s / scene.model.opt.timestep)
    t0 = time.perf_counter()
    for _ in range(n):
        mujoco.mj_step(scene.model, data)
    return (time.perf_counter() - t0) / sim_s


def robosuite_env(steps: int, camera: bool) -> float:
    import numpy as np

    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        import robosuite

        env = robosuite.make(
            "NutAssembly",
            robots="Panda",
            has_renderer=False,
            has_offscreen_renderer=camera,
            use_camera_obs=camera,
            camera_names="agentview",
            camera_heights=128,
            camera_widths=128,
            camera_depths=camera,
            control_freq=20,
            horizon=steps + 10,
        )
        env.reset()
    low, _high = env.action_spec
    action = np.zeros_like(low)
    t0 = time.perf_counter()
    for _ in range(steps):
        env.step(action)
    wall = time.perf_counter() - t0
    env.close()
    return wall / (steps / 20.0)


def _cpu_s() -> float:
    """CPU seconds of this process and its reaped children (the log writer)."""
    me, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return me.ru_utime + me.ru_stime + kids.ru_utime + kids.ru_stime


HSIM_CONDITIONS = {  # name -> RunConfig overrides
    "nolog": {"log": False},
    "log_inline": {"log": True, "log_process": False},
    "log": {"log": True, "log_process": True},  # the default of a one-worker run
}


def hsim_oracle(episodes: int) -> dict[str, dict[str, float]]:
    """The same seeded episodes under each condition, interleaved seed by seed
    (so drifts in machine speed hit every condition alike).

    Returns per condition: wall s per sim s of the episodes, CPU s per sim s of
    the runs (writer process included), log bytes per sim s, successes, and the
    run-level start-up wait for the writer process.
    """
    from hsim.loop import RunConfig, run_episodes

    acc = {k: {"wall": 0.0, "sim": 0.0, "cpu": 0.0, "bytes": 0.0, "ok": 0, "boot": 0.0} for k in HSIM_CONDITIONS}
    per_seed: dict[str, list[float]] = {k: [] for k in (*HSIM_CONDITIONS, "bare")}
    for seed in range(episodes):
        per_seed["bare"].append(bare_physics(10.0))  # beside each seed's episodes: the same drift
        for name, overrides in HSIM_CONDITIONS.items():
            with tempfile.TemporaryDirectory() as tmp:
                config = RunConfig(scene=SCENE, perception="oracle", episodes=1, seed=seed, out_dir=Path(tmp),
                                   **overrides)
                cpu0 = _cpu_s()
                t0 = time.perf_counter()
                summary = run_episodes(config, progress=False)
                run_wall = time.perf_counter() - t0
                a = acc[name]
                a["cpu"] += _cpu_s() - cpu0
                a["bytes"] += sum(f.stat().st_size for f in Path(tmp).glob("*.mcap"))
            e = summary["episodes_list"][0]
            a["wall"] += e["wall_s"]
            a["sim"] += e["sim_s"]
            a["ok"] += int(e["success"])
            a["boot"] += run_wall - e["wall_s"]  # scene load, GL context, writer start, summary
            per_seed[name].append(e["wall_s"] / e["sim_s"])
    out = {}
    for name, a in acc.items():
        out[name] = {"wall_per_sim_s": a["wall"] / a["sim"], "cpu_per_sim_s": a["cpu"] / a["sim"],
                     "bytes_per_sim_s": a["bytes"] / a["sim"], "successes": a["ok"],
                     "run_setup_s": a["boot"] / episodes,
                     "per_seed_wall_per_sim_s": per_seed[name]}
    out["bare"] = {"per_seed_wall_per_sim_s": per_seed["bare"]}
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--episodes", type=int, default=3, help="hsim oracle episodes (default 3)")
    parser.add_argument("--robosuite-steps", type=int, default=200, help="robosuite env steps at 20 Hz (default 200 = 10 s)")
    parser.add_argument("--logging-only", action="store_true",
                        help="only the hsim conditions (no bare physics, no robosuite)")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()

    results: dict[str, float] = {}
    if not args.logging_only:
        results["bare_physics_wall_per_sim_s"] = bare_physics()
        results["robosuite_rgbd_wall_per_sim_s"] = robosuite_env(args.robosuite_steps, camera=True)
        results["robosuite_nocam_wall_per_sim_s"] = robosuite_env(args.robosuite_steps, camera=False)
    hsim = hsim_oracle(args.episodes)
    bare_seeds = hsim.pop("bare")["per_seed_wall_per_sim_s"]
    for name, r in hsim.items():
        results[f"hsim_oracle_{name}_wall_per_sim_s"] = r["wall_per_sim_s"]
        results[f"hsim_oracle_{name}_cpu_per_sim_s"] = r["cpu_per_sim_s"]
        results[f"hsim_oracle_{name}_run_setup_s"] = r["run_setup_s"]
    hs = results["hsim_oracle_nolog_wall_per_sim_s"]
    if not args.logging_only:
        results["speedup_vs_robosuite_rgbd"] = results["robosuite_rgbd_wall_per_sim_s"] / hs
        results["speedup_vs_robosuite_nocam"] = results["robosuite_nocam_wall_per_sim_s"] / hs
        results["overhead_over_bare_physics_pct"] = 100.0 * (hs / results["bare_physics_wall_per_sim_s"] - 1.0)
    # the same, with bare physics timed beside each seed's episodes (a machine whose speed drifts between the
    # two measurements above moves that figure by tens of percent; this one is paired seed by seed)
    paired = sorted(a / b for a, b in zip(hsim["nolog"]["per_seed_wall_per_sim_s"], bare_seeds))
    results["overhead_over_bare_physics_paired_median_pct"] = 100.0 * (paired[len(paired) // 2] - 1.0)
    for name, key in (("log", "logging"), ("log_inline", "logging_inline")):
        results[f"{key}_overhead_pct"] = 100.0 * (hsim[name]["wall_per_sim_s"] / hs - 1.0)
        ratios = [a / b for a, b in zip(hsim[name]["per_seed_wall_per_sim_s"], hsim["nolog"]["per_seed_wall_per_sim_s"])]
        results[f"{key}_overhead_median_seed_pct"] = 100.0 * (sorted(ratios)[len(ratios) // 2] - 1.0)
        results[f"{key}_cpu_overhead_pct"] = 100.0 * (hsim[name]["cpu_per_sim_s"] / hsim["nolog"]["cpu_per_sim_s"] - 1.0)
    results["log_bytes_per_sim_s"] = hsim["log"]["bytes_per_sim_s"]
    results["hsim_oracle_successes"] = min(r["successes"] for r in hsim.values())
    if args.json:
        print(json.dumps(results, indent=2))
    else:
        for k, v in results.items():
            print(f"{k:<44} {v:12.4f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
