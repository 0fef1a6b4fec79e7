"""Wall time per simulated second: hsim's closed loop vs robosuite's own env vs bare physics.

    python benchmarks/loop_speed.py [--episodes 3] [--robosuite-steps 200]

One run measures, on this machine:

1. bare physics: ``mj_step`` on the nut assembly model, no rendering
   (the real-time factor the loop cannot beat);
2. robosuite's NutAssembly env stepped at 20 Hz with a 128x128 RGB-D
   ``agentview`` observation, the way a robosuite user closes a vision loop,
   and the same env with no camera at all (zero actions; the cost is the
   env's stepping, not the policy);
3. ``hsim run --perception oracle`` episodes (rendering only at decisions),
   with MCAP logging off and on.

and prints wall seconds per simulated second for each and the ratios.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import os
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

REPO = Path(__file__).resolve().parents[1]
SCENE = REPO / "scenes" / "nut_assembly.xml"


def bare_physics(sim_s: float = 20.0) -> float:
    import mujoco

    from hsim.scene import load

    scene = load(SCENE)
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


def hsim_oracle(episodes: int, log: bool) -> tuple[float, dict]:
    from hsim.runner import RunConfig, run_episodes

    with tempfile.TemporaryDirectory() as tmp:
        config = RunConfig(scene=SCENE, perception="oracle", episodes=episodes, seed=0, out_dir=Path(tmp), log=log)
        summary = run_episodes(config, progress=False)
    wall = sum(e["wall_s"] for e in summary["episodes_list"])
    sim = sum(e["sim_s"] for e in summary["episodes_list"])
    return wall / sim, summary


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--episodes", type=int, default=3, help="hsim oracle episodes (default 3)")
    parser.add_argument("--robosuite-steps", type=int, default=200, help="robosuite env steps at 20 Hz (default 200 = 10 s)")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()

    results: dict[str, float] = {}
    results["bare_physics_wall_per_sim_s"] = bare_physics()
    results["robosuite_rgbd_wall_per_sim_s"] = robosuite_env(args.robosuite_steps, camera=True)
    results["robosuite_nocam_wall_per_sim_s"] = robosuite_env(args.robosuite_steps, camera=False)
    results["hsim_oracle_nolog_wall_per_sim_s"], _ = hsim_oracle(args.episodes, log=False)
    results["hsim_oracle_log_wall_per_sim_s"], summary = hsim_oracle(args.episodes, log=True)
    hs = results["hsim_oracle_nolog_wall_per_sim_s"]
    results["speedup_vs_robosuite_rgbd"] = results["robosuite_rgbd_wall_per_sim_s"] / hs
    results["speedup_vs_robosuite_nocam"] = results["robosuite_nocam_wall_per_sim_s"] / hs
    results["overhead_over_bare_physics_pct"] = 100.0 * (hs / results["bare_physics_wall_per_sim_s"] - 1.0)
    results["logging_overhead_pct"] = 100.0 * (results["hsim_oracle_log_wall_per_sim_s"] / hs - 1.0)
    results["hsim_oracle_successes"] = summary["successes"]
    if args.json:
        print(json.dumps(results, indent=2))
    else:
        for k, v in results.items():
            print(f"{k:<40} {v:10.4f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
