"""What MCAP episode logging costs per simulated second, at the default rates.

    python benchmarks/logging_overhead.py [--sim-s 8] [--image-rate-hz 4] [--decision-period-s 4]
                                          [--image-format png|jpeg] [--no-reflection]

One run, the same seeded scene stepped twice with ``mujoco.mj_step`` (2 ms):

1. ``off``: physics + an RGB-D render at each decision frame (every
   ``--decision-period-s`` of sim time), nothing logged;
2. ``on``: the same plus :class:`hsim.log.writer.EpisodeLogger` at its default
   rates: ``/tf`` (every free body, ``ee``, ``target``) and ``/joint_states``
   at 50 Hz, the camera image stream at 4 Hz (rendered for the log, except
   where a decision frame is reused), and per decision the depth image, the
   overlay, ``/hsim/decision`` and two ``/hsim/event`` messages.

It prints wall seconds per simulated second for both, the overhead, where it
goes (logger calls vs. the extra renders of the image stream), and bytes per
simulated second with a per-topic split. The closed-loop runner's own
benchmark (``benchmarks/loop_speed.py``) measures the overhead on real
episodes; this one isolates the logger. ``--no-reflection`` switches off the
renderer's reflection pass (an experiment: that pass dominates software-EGL
RGB rendering of this scene).
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

REPO = Path(__file__).resolve().parents[1]
SCENE = REPO / "scenes" / "nut_assembly.xml"


def run(sim_s: float, image_rate_hz: float, decision_period_s: float, image_format: str,
        no_reflection: bool, log_dir: Path | None) -> dict[str, float]:
    import mujoco
    import numpy as np

    from hsim.failures import Outcome
    from hsim.log.messages import DecisionMessage, EventKind, EventMessage
    from hsim.log.images import ImageEncoding, draw_overlay
    from hsim.log.writer import EpisodeLogger, LogRates
    from hsim.world.render import CameraRenderer
    from hsim.scene import load

    scene = load(SCENE)
    model, task = scene.model, scene.task
    data = mujoco.MjData(model)
    cam_spec = task.camera
    bodies = [o.body for o in task.objects]
    body_ids = [scene.body_id(b) for b in bodies]
    grip_site = scene.site_id(task.robot.grip_site)
    joints = [*task.robot.arm_joints, *task.robot.gripper_joints]
    qadr = np.array([scene.joint_qpos_adr(j) for j in joints])
    vadr = np.array([scene.joint_dof_adr(j) for j in joints])
    n_steps = int(round(sim_s / model.opt.timestep))
    renderer = CameraRenderer(model, cam_spec.name, cam_spec.width, cam_spec.height)
    if no_reflection:
        renderer._renderer._scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0  # experiment only
    renderer.rgb(data)  # warm the GL context

    def episode(logging: bool) -> dict[str, float]:
        scene.reset(data, 0)
        cam = scene.camera_model(data)
        log = None
        t_log = t_stream_render = 0.0
        if logging:
            log = EpisodeLogger(log_dir, 0, scene=str(SCENE), perception="benchmark", encoding=ImageEncoding(image_format),
                                rates=LogRates(image_rate_hz=image_rate_hz))
            log.log_calibration(0.0, cam.name, cam.K, cam.width_px, cam.height_px, cam.T_world_cam)
        next_decision_s = 0.0
        t0 = time.perf_counter()
        for i in range(n_steps + 1):
            t = float(data.time)
            frame = None
            if t + 1e-9 >= next_decision_s:  # a decision: the loop renders RGB-D anyway
                frame = (renderer.rgb(data), renderer.depth_m(data))
                next_decision_s += decision_period_s
            if log is not None:
                ta = time.perf_counter()
                if frame is not None:
                    rgb, depth = frame
                    uv = np.array([[40.0, 50.0], [80.0, 70.0]])
                    log.log_image(t, cam.name, rgb)
                    log.log_depth(t, cam.name, depth)
                    log.log_overlay(t, cam.name, draw_overlay(rgb, uv, ["handle", "peg"]))
                    log.log_decision(t, DecisionMessage(
                        sub_task="pick", sub_task_index=0, camera=cam.name, labels=["handle", "peg"],
                        pixels_uv=uv.tolist(), all_pixels_uv={}, confidence=0.9, class_probs=None,
                        target_world_m={"handle": data.xpos[body_ids[0]].tolist()}))
                    log.log_event(t, EventMessage(kind=EventKind.PRIMITIVE_START, primitive="pick"))
                if log.due_image(t):
                    tr = time.perf_counter()
                    rgb = renderer.rgb(data)
                    t_stream_render += time.perf_counter() - tr
                    log.log_image(t, cam.name, rgb)
                if log.due_state(t):
                    poses = {b: (data.xpos[bid], data.xquat[bid]) for b, bid in zip(bodies, body_ids)}
                    ee_quat = np.empty(4)
                    mujoco.mju_mat2Quat(ee_quat, data.site_xmat[grip_site])
                    poses["ee"] = (data.site_xpos[grip_site], ee_quat)
                    poses["target"] = (data.xpos[body_ids[0]], data.xquat[body_ids[0]])
                    log.log_transforms(t, poses)
                    log.log_joint_states(t, joints, data.qpos[qadr], data.qvel[vadr], data.qfrc_actuator[vadr])
                t_log += time.perf_counter() - ta
            if i < n_steps:
                mujoco.mj_step(model, data)
        wall = time.perf_counter() - t0
        out = {"wall_s": wall, "log_calls_s": t_log - t_stream_render, "stream_render_s": t_stream_render}
        if log is not None:
            ta = time.perf_counter()
            log.close(Outcome(success=False))
            out["close_s"] = time.perf_counter() - ta
            out["bytes"] = float(log.path.stat().st_size)
            out["path"] = str(log.path)  # type: ignore[assignment]
        return out

    off = episode(False)
    on = episode(True)
    renderer.close()
    return {"off": off, "on": on, "sim_s": sim_s}  # type: ignore[return-value]


def topic_bytes(path: str) -> dict[str, tuple[int, int]]:
    """Uncompressed message bytes and count per topic."""
    from mcap.reader import make_reader

    sizes: dict[str, list[int]] = defaultdict(lambda: [0, 0])
    with open(path, "rb") as f:
        for _s, ch, msg in make_reader(f).iter_messages(log_time_order=False):
            sizes[ch.topic][0] += len(msg.data)
            sizes[ch.topic][1] += 1
    return {k: (v[0], v[1]) for k, v in sizes.items()}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sim-s", type=float, default=8.0, help="simulated seconds per condition (default 8)")
    ap.add_argument("--image-rate-hz", type=float, default=4.0, help="log image stream rate (default 4, the logger's)")
    ap.add_argument("--decision-period-s", type=float, default=4.0, help="sim seconds between decision frames (default 4)")
    ap.add_argument("--image-format", choices=("png", "jpeg"), default="png")
    ap.add_argument("--no-reflection", action="store_true", help="render without the reflection pass (experiment)")
    args = ap.parse_args(argv)

    with tempfile.TemporaryDirectory() as tmp:
        r = run(args.sim_s, args.image_rate_hz, args.decision_period_s, args.image_format, args.no_reflection, Path(tmp))
        per_topic = topic_bytes(r["on"]["path"])
    sim_s = r["sim_s"]
    off, on = r["off"], r["on"]
    print(f"logging overhead, nut assembly, {sim_s:g} s of sim time per condition, images {args.image_rate_hz:g} Hz "
          f"{args.image_format}, decisions every {args.decision_period_s:g} s"
          + (", no reflection pass" if args.no_reflection else ""))
    print(f"  off: {off['wall_s'] / sim_s * 1000:8.1f} ms wall per sim s")
    print(f"  on:  {on['wall_s'] / sim_s * 1000:8.1f} ms wall per sim s  (+{100 * (on['wall_s'] / off['wall_s'] - 1):.0f}%)")
    print(f"       of which logger calls  {on['log_calls_s'] / sim_s * 1000:7.1f} ms/sim s "
          f"(+{100 * on['log_calls_s'] / off['wall_s']:.0f}% of off), close {on['close_s'] * 1000:.1f} ms")
    print(f"       image-stream renders   {on['stream_render_s'] / sim_s * 1000:7.1f} ms/sim s "
          f"(+{100 * on['stream_render_s'] / off['wall_s']:.0f}% of off)")
    print(f"  file: {on['bytes'] / sim_s / 1024:.1f} KiB per sim s ({on['bytes'] / 1e6:.2f} MB for {sim_s:g} s; "
          f"target < 1 MB/s)")
    print("  per topic (uncompressed message bytes per sim s, count):")
    for topic, (nbytes, count) in sorted(per_topic.items(), key=lambda kv: -kv[1][0]):
        print(f"    {topic:<38} {nbytes / sim_s / 1024:8.1f} KiB/s  {count:6d}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
