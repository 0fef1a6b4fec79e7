"""Scripted pick + place of both nuts with the controllers package, keypoints read from sites.

This measures the controllers alone (no camera, no network): the keypoints are
the scene's keypoint sites / peg tops read from the simulator, standing in for
perception. Success is robosuite's NutAssembly rule: each nut within 3 cm of
its peg in x and y, centre below table + 5 cm (z < 0.87), grip site more than
~4.2 cm from the nut (1 - tanh(10 d) < 0.6).

    python benchmarks/controllers_demo.py --seeds 50 [--start 0] [--retries 2] [--keypoint-noise-m 0.002]
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import mujoco
import numpy as np

from controllers import RobotConfig, RobotIO, TrackingResult, Workspace, bind
from controllers.primitives import MotionPrimitives, PrimitiveResult

ROOT = Path(__file__).resolve().parents[1]
SCENE = ROOT / "scenes" / "nut_assembly.xml"
PAIRS = (("SquareNut", "peg1"), ("RoundNut", "peg2"))


def robosuite_success(model: mujoco.MjModel, data: mujoco.MjData, task: dict, grip_site: int) -> dict[str, bool]:
    succ = task["success"]
    table_z = task["table"]["top_z_m"]
    out = {}
    for o, peg in PAIRS:
        obj = next(x for x in task["objects"] if x["name"] == o)
        p = data.xpos[model.body(obj["body"]).id]
        q = data.xpos[model.body(peg).id]
        d = float(np.linalg.norm(data.site_xpos[grip_site] - p))
        out[o] = bool(abs(p[0] - q[0]) < succ["xy_tolerance_m"] and abs(p[1] - q[1]) < succ["xy_tolerance_m"]
                      and p[2] < table_z + succ["max_height_above_table_m"]
                      and 1 - math.tanh(succ["reach_scale_per_m"] * d) < succ["max_reach_reward"])
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--start", type=int, default=0)
    ap.add_argument("--retries", type=int, default=2, help="extra pick attempts after a missed grasp")
    ap.add_argument("--json", type=Path, default=None, help="write per-seed results here")
    ap.add_argument("--keypoint-noise-m", type=float, default=0.0,
                    help="std of Gaussian noise added to every keypoint coordinate (stand-in for perception error)")
    args = ap.parse_args(argv)

    from hsim.scene import load  # the demo uses hsim only to load and reset the scene

    scene = load(SCENE)
    model = scene.model
    task = json.loads(Path(scene.task.source).read_text())
    data = mujoco.MjData(model)
    cfg = RobotConfig.from_mapping(task["robot"])
    robot = bind(cfg, model)
    scene.reset(data, 0)
    prims = MotionPrimitives(robot, Workspace.for_robot(robot, data, task["table"]["top_z_m"]))
    io = RobotIO(robot, data)
    kp = {k["name"]: k for k in task["keypoints"]}

    noise_rng = np.random.default_rng(12345)

    def keypoint(name: str) -> np.ndarray:
        k = kp[name]
        if k.get("site"):
            p = data.site_xpos[model.site(k["site"]).id].copy()
        else:
            p = data.xpos[model.body(k["body"]).id] + np.array(k.get("offset_m", [0, 0, 0]))
        return p + noise_rng.normal(0.0, args.keypoint_noise_m, 3) if args.keypoint_noise_m > 0 else p

    rows = []
    all_ik: list[float] = []
    all_ik_pos: list[float] = []
    all_ik_rot: list[float] = []
    all_ruckig: list[float] = []
    track = TrackingResult()
    for seed in range(args.start, args.start + args.seeds):
        scene.reset(data, seed)
        t0 = time.perf_counter()
        failure = None
        results: list[PrimitiveResult] = []
        for obj_name, peg in PAIRS:
            obj = next(x for x in task["objects"] if x["name"] == obj_name)
            for _attempt in range(1 + args.retries):
                pick = prims.pick(io, keypoint(f"{obj_name}_handle"), keypoint(f"{obj_name}_center"),
                                  obj["grasp_offset_m"], place_hint_world_m=keypoint(f"{peg}_top"))
                results.append(pick)
                if pick.success or pick.failure_kind != "GraspFailed":
                    break
            if not pick.success:
                failure = pick.failure
                break
            place = prims.place(io, keypoint(f"{peg}_top"), pick.grasp)
            results.append(place)
            if not place.success:
                failure = place.failure
                break
        wall = time.perf_counter() - t0
        ok = robosuite_success(model, data, task, robot.grip_site_id)
        success = failure is None and all(ok.values())
        if failure is None and not success:
            failure = f"robosuite success rule not met: {ok}"
        for r in results:
            all_ik += r.ik_wall_s
            all_ik_pos += [i.position_error_m for i in r.ik]
            all_ik_rot += [i.rotation_error_deg for i in r.ik]
            all_ruckig += r.ruckig_wall_s
            track.merge(r.tracking)
        finite = bool(np.all(np.isfinite(data.qpos)))
        row = {"seed": seed, "success": success, "sim_s": round(data.time, 3), "wall_s": round(wall, 3),
               "picks": sum(r.name == "pick" for r in results), "failure": failure, "finite": finite,
               "max_tracking_error_rad": round(max(r.tracking.max_error_rad for r in results), 5),
               "clipped_steps": sum(r.tracking.clipped_steps for r in results),
               "min_limit_margin_rad": round(min(r.tracking.min_limit_margin_rad for r in results), 4)}
        rows.append(row)
        print(json.dumps(row), flush=True)
    n_ok = sum(r["success"] for r in rows)
    sim = sum(r["sim_s"] for r in rows)
    wall = sum(r["wall_s"] for r in rows)
    summary = {
        "seeds": len(rows), "successes": n_ok, "success_rate": n_ok / max(1, len(rows)),
        "sim_s_mean": sim / max(1, len(rows)), "wall_s_mean": wall / max(1, len(rows)),
        "wall_per_sim_s": wall / max(sim, 1e-9),
        "ik_targets": len(all_ik), "ik_wall_ms_mean": 1e3 * float(np.mean(all_ik)), "ik_wall_ms_max": 1e3 * float(np.max(all_ik)),
        "ik_pos_err_mm_max": 1e3 * float(np.max(all_ik_pos)), "ik_rot_err_deg_max": float(np.max(all_ik_rot)),
        "ruckig_segments": len(all_ruckig), "ruckig_wall_us_mean": 1e6 * float(np.mean(all_ruckig)),
        "ruckig_wall_us_max": 1e6 * float(np.max(all_ruckig)),
        "max_tracking_error_rad": track.max_error_rad, "clipped_steps": track.clipped_steps,
        "max_torque_ratio": track.max_torque_ratio, "min_limit_margin_rad": track.min_limit_margin_rad,
        "all_finite": all(r["finite"] for r in rows),
    }
    print(json.dumps(summary, indent=1))
    if args.json:
        args.json.write_text(json.dumps({"summary": summary, "episodes": rows}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
