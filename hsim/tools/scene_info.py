"""``hsim scene``: what a scene holds, and a picture of its keypoints."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from hsim.scene.camera import perception_camera
from hsim.outputs import check_output_file
from hsim.world.render import CameraRenderer
from hsim.world.truth import keypoint_body_ids, keypoint_visibility, keypoints_world
from hsim.scene import load
from perception.geometry.camera import intrinsics_from_fovy


@dataclass(frozen=True)
class SceneRequest:
    """What ``hsim scene`` describes.

    Attributes:
        scene: scene MJCF file, e.g. scenes/nut_assembly.xml.
        seed: placement seed of the description and of --render.
        render: write the perception frame with every keypoint's projection drawn on it to this PNG.
        calibration: camera calibration file (default: the scene's own camera).
    """

    scene: Path = field(metadata={"positional": True})
    seed: int = 0
    render: Path | None = field(default=None, metadata={"metavar": "PNG"})
    calibration: Path | None = None


def describe_scene(path: str | Path, seed: int = 0, calibration: Path | None = None) -> dict[str, Any]:
    scene = load(path)
    m, task = scene.model, scene.task
    data = mujoco.MjData(m)
    scene.reset(data, seed)
    cameras = []
    for i in range(m.ncam):
        name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_CAMERA, i)
        is_perception = name == task.camera.name
        w, h = (task.camera.width, task.camera.height) if is_perception else (m.vis.global_.offwidth, m.vis.global_.offheight)
        cameras.append({
            "name": name, "perception": is_perception, "width": w, "height": h, "fovy_deg": float(m.cam_fovy[i]),
            "K": intrinsics_from_fovy(float(m.cam_fovy[i]), w, h).round(4).tolist(),
        })
    cam = perception_camera(scene, data, calibration)
    kp_world = keypoints_world(m, data, task)
    uv, z = cam.project(kp_world)
    keypoints = [
        {"name": kp.name, "body": kp.body, "site": kp.site, "pos_world_m": kp_world[i].round(5).tolist(),
         "pixel_uv": uv[i].round(2).tolist(), "pixel_size_mm": round(1000 * cam.pixel_size_m(float(z[i])), 2)}
        for i, kp in enumerate(task.keypoints)
    ]
    return {
        "scene": str(path),
        "task": task.name,
        "bodies": [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, i) for i in range(m.nbody)],
        "cameras": cameras,
        "perception_camera": {"name": cam.name, "source": cam.source, "K": cam.K.round(4).tolist(),
                              "T_world_cam": cam.T_world_cam.round(5).tolist()},
        "subtasks": [{"name": s.name, "primitive": s.primitive, "object": s.object, "keypoints": list(s.keypoints)}
                     for s in task.subtasks],
        "keypoints": keypoints,
        "seed": seed,
    }


def format_scene(info: dict[str, Any]) -> str:
    lines = [f"scene {info['scene']}  (task {info['task']})", f"bodies ({len(info['bodies'])}): " + ", ".join(info["bodies"]), "cameras:"]
    for c in info["cameras"]:
        K = c["K"]
        mark = "  <- perception" if c["perception"] else ""
        lines.append(f"  {c['name']:<20} {c['width']}x{c['height']}  fovy {c['fovy_deg']:.1f} deg  "
                     f"fx=fy={K[0][0]:.2f} cx={K[0][2]:.2f} cy={K[1][2]:.2f}{mark}")
    lines.append("sub-tasks:")
    for i, s in enumerate(info["subtasks"]):
        lines.append(f"  {i}. {s['name']:<22} {s['primitive']:<6} {s['object']:<10} keypoints: {', '.join(s['keypoints'])}")
    lines.append(f"keypoints (seed {info['seed']}):")
    for k in info["keypoints"]:
        p, uv = k["pos_world_m"], k["pixel_uv"]
        lines.append(f"  {k['name']:<18} world ({p[0]:+.3f}, {p[1]:+.3f}, {p[2]:+.3f}) m  pixel ({uv[0]:6.2f}, {uv[1]:6.2f})  "
                     f"{k['pixel_size_mm']:.1f} mm/px")
    if "render" in info:
        lines.append(f"wrote {info['render']}")
    return "\n".join(lines)


def render_keypoints(path: str | Path, out_png: str | Path, seed: int = 0, calibration: Path | None = None,
                     scale: int = 4) -> Path:
    """Write the perception camera's frame with every keypoint's projection drawn on it.

    The frame is rendered at the task's resolution and enlarged ``scale`` times
    (nearest neighbour) so the pixels the network sees stay visible. Visible
    keypoints are filled circles, occluded ones hollow.
    """
    import cv2

    check_output_file(out_png, (".png",), what="--render image")  # before any work

    scene = load(path)
    data = mujoco.MjData(scene.model)
    scene.reset(data, seed)
    cam = perception_camera(scene, data, calibration)
    t = scene.task
    with CameraRenderer(scene.model, t.camera.name, t.camera.width, t.camera.height) as r:
        rgb = r.rgb(data)
        seg = r.segmentation_body(data)
    uv, z = cam.project(keypoints_world(scene.model, data, t))
    windows = np.array([kp.visibility_window_px for kp in t.keypoints])
    visible = keypoint_visibility(uv, z, keypoint_body_ids(scene.model, t), seg, windows)
    big = cv2.resize(rgb, (rgb.shape[1] * scale, rgb.shape[0] * scale), interpolation=cv2.INTER_NEAREST)
    bgr = cv2.cvtColor(big, cv2.COLOR_RGB2BGR)
    colours = [(0, 200, 0), (255, 0, 255), (0, 128, 255), (255, 128, 0), (0, 0, 255), (255, 255, 0)]
    for i, kp in enumerate(t.keypoints):
        if not np.all(np.isfinite(uv[i])):
            continue
        centre = (int(round((uv[i, 0] + 0.5) * scale - 0.5)), int(round((uv[i, 1] + 0.5) * scale - 0.5)))
        col = colours[i % len(colours)]
        cv2.circle(bgr, centre, 5, col, -1 if visible[i] else 1, lineType=cv2.LINE_AA)
        cv2.putText(bgr, kp.name, (centre[0] + 7, centre[1] + 4), cv2.FONT_HERSHEY_SIMPLEX, 0.4, col, 1, cv2.LINE_AA)
    out_png = Path(out_png)
    out_png.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(out_png), bgr):
        from hsim.errors import HsimError

        raise HsimError(f"could not write {out_png} (is the suffix an image format, e.g. .png?)")
    return out_png
