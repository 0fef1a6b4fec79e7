"""Per-decision latency of the SEA Net loop: render, inference, back-projection, IK.

    python benchmarks/seanet_latency.py [--scene SCENE] [--frames 200] [--threads 2] [--compare OTHER.seanet.pt]

Renders the perception camera on seeded resets, runs the default checkpoint on
each frame (``infer``: everything ``SeaNetPolicy.decide`` does, the view's
preprocessing, e.g. the heightmap, included; ``preprocess`` and ``network`` time its two
main parts apart on the same frame), back-projects the chosen keypoints
and solves the IK of the first waypoint, and prints the median, mean and p95 of
each stage in milliseconds. With --compare, another checkpoint (e.g. the
previous default, ``tests/data/golden_seanet.pt``) runs on the same frames right
after the default (``infer_compare``), so the two share the machine's state.
``--scene`` times another task's default checkpoint (``scenes/<task>.seanet.pt``), e.g. the
wide-reset scenes ``scenes/nut_assembly_d1.xml`` / ``_d2.xml``, whose bar is 50 ms.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

REPO = Path(__file__).resolve().parents[1]


def _infer_parts(policy, obs) -> tuple[float, float]:
    """(preprocessing, network) seconds of one decision on ``obs``, timed apart: the view (e.g. the
    heightmap built from the depth) and the network's forward pass."""
    import torch

    from perception.policies.sea_net_policy import ViewedInput

    t0 = time.perf_counter()
    inp = ViewedInput(policy.view, obs, policy.image_hw)
    t1 = time.perf_counter()
    grip = torch.tensor([obs.gripper_opening], dtype=torch.float32) if policy.model.config.gripper_input else None
    with torch.no_grad():
        policy.model(inp.tensor.to(policy.device), grip)
    return t1 - t0, time.perf_counter() - t1


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--scene", type=Path, default=REPO / "scenes" / "nut_assembly.xml",
                        help="the task scene whose default checkpoint is timed (default: nut assembly)")
    parser.add_argument("--frames", type=int, default=200)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--compare", type=Path, default=None, help="a second checkpoint to time on the same frames")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()

    from controllers.primitives import R_world_grip_topdown
    from hsim.errors import HsimError
    from hsim.world.render import CameraRenderer
    from hsim.loop import Resources, RunConfig
    from hsim.world.targets import back_project_keypoints
    from hsim.policies import load_policy
    from perception.policies.policy import Observation

    config = RunConfig(scene=args.scene, perception="oracle", log=False)
    res = Resources(config)
    task = res.scene.task
    try:
        policy = load_policy("seanet", None, task, num_threads=args.threads).for_episode(None)
        other = load_policy("seanet", args.compare, task, num_threads=args.threads).for_episode(None) \
            if args.compare else None
    except HsimError as exc:  # a missing checkpoint or one for another task: one line, not a traceback
        res.close()
        print(f"seanet_latency: {exc}", file=sys.stderr)
        return 2
    data = mujoco.MjData(res.scene.model)
    times: dict[str, list[float]] = {"render": [], "infer": [], "preprocess": [], "network": [], "back_project": [],
                                     "ik": [], "infer_compare": []}
    renderer: CameraRenderer = res.renderer
    for i in range(args.frames):
        res.scene.reset(data, 20000 + i)
        cam = res.scene.camera_model(data)
        t0 = time.perf_counter()
        obs = Observation(rgb=renderer.rgb(data), depth_m=renderer.depth_m(data), time_s=0.0, camera=cam,
                          gripper_opening=1.0)
        t1 = time.perf_counter()
        decision = policy.decide(obs)
        t2 = time.perf_counter()
        targets = back_project_keypoints(decision, task, cam, obs.depth_m)
        t3 = time.perf_counter()
        pre, net = _infer_parts(policy, obs)
        times["preprocess"].append(pre)
        times["network"].append(net)
        if other is not None:
            t4 = time.perf_counter()
            other.decide(obs)
            times["infer_compare"].append(time.perf_counter() - t4)
        if decision.subtask is not None and targets.all_valid:
            p = targets.pos_world_m[0] + np.array([0.0, 0.0, 0.10])
            q0 = data.qpos[res.robot.arm_qpos_adr].copy()
            ik = res.primitives.ik.solve(p, R_world_grip_topdown(0.0), q0, raise_on_failure=False)
            times["ik"].append(ik.wall_s)
        times["render"].append(t1 - t0)
        times["infer"].append(t2 - t1)
        times["back_project"].append(t3 - t2)
    res.close()
    out = {k: {"median_ms": round(1000 * float(np.median(v)), 2), "mean_ms": round(1000 * float(np.mean(v)), 2),
               "p95_ms": round(1000 * float(np.percentile(v, 95)), 2)} for k, v in times.items() if v}
    out["threads"] = args.threads
    out["scene"] = str(args.scene)
    if args.json:
        print(json.dumps(out, indent=2))
    else:
        for k, v in out.items():
            print(f"{k:<14} {v}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
