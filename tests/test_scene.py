"""The nut assembly scene: loading, reset, rendered depth round trip, keypoints, errors."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys

import mujoco
import numpy as np
import pytest

from hsim.errors import CameraNotFound, InvalidTask, MalformedScene, SceneNotFound
from hsim.world.truth import keypoint_body_ids, keypoint_visibility, keypoints_world
from hsim.world.render import CameraRenderer
from hsim.scene import load
from hsim.success import WorldPoints
from perception.geometry.camera import sample_depth

from .conftest import NUT_SCENE


def test_scene_file_is_portable() -> None:
    text = NUT_SCENE.read_text()
    assert 'file="/' not in text and "site-packages" not in text


def test_load_names_and_camera(nut_scene) -> None:
    names = {mujoco.mj_id2name(nut_scene.model, mujoco.mjtObj.mjOBJ_BODY, i) for i in range(nut_scene.model.nbody)}
    assert {"SquareNut_main", "RoundNut_main", "peg1", "peg2", "robot0_base"} <= names
    assert nut_scene.task.camera.name in nut_scene.camera_names()
    assert [s.primitive for s in nut_scene.task.subtasks] == ["pick", "place", "pick", "place"]


def test_reset_is_reproducible_and_follows_robosuite_ranges(nut_scene) -> None:
    m = nut_scene.model
    d1, d2 = mujoco.MjData(m), mujoco.MjData(m)
    nut_scene.reset(d1, 7)
    nut_scene.reset(d2, 7)
    np.testing.assert_array_equal(d1.qpos, d2.qpos)
    nut_scene.reset(d2, 8)
    assert not np.allclose(d1.qpos, d2.qpos)
    yaws = []
    for seed in range(40):
        pl = nut_scene.sample_placements(seed)
        for obj in nut_scene.task.objects:
            pos, quat = pl[obj.name]
            p = obj.placement
            assert p.x_range_m[0] <= pos[0] <= p.x_range_m[1]
            assert p.y_range_m[0] <= pos[1] <= p.y_range_m[1]
            yaws.append(2 * np.arctan2(quat[3], quat[0]) % (2 * np.pi))
    assert np.ptp(yaws) > 5.0  # random yaw over the whole circle
    # after settling the nuts rest on the table
    for obj in nut_scene.task.objects:
        z = d1.xpos[nut_scene.body_id(obj.body)][2]
        assert 0.82 < z < 0.84


def test_back_projection_round_trip_on_rendered_depth(nut_scene) -> None:
    """1000 random visible surface points across 20 seeds: median <= 1 mm, p95 <= 3 mm."""
    m = nut_scene.model
    d = mujoco.MjData(m)
    rng = np.random.default_rng(0)
    t = nut_scene.task.camera
    errors_m = []
    geomgroup = np.array([0, 1, 1, 0, 0, 0], dtype=np.uint8)  # visual geoms, as rendered
    geom_id = np.zeros(1, dtype=np.int32)
    with CameraRenderer(m, t.name, t.width, t.height) as renderer:
        for seed in range(20):
            nut_scene.reset(d, seed)
            cam = nut_scene.camera_model(d)
            depth = renderer.depth_m(d)
            found = 0
            while found < 50:
                # a random surface point the camera sees: cast a ray through a random sub-pixel
                uv = rng.uniform([0, 0], [t.width - 1, t.height - 1])
                ray = cam.T_world_cam[:3, :3] @ np.linalg.inv(cam.K) @ np.array([uv[0], uv[1], 1.0])
                ray /= np.linalg.norm(ray)
                dist = mujoco.mj_ray(m, d, cam.T_world_cam[:3, 3], ray, geomgroup, 1, -1, geom_id)
                if dist < 0:
                    continue
                p = cam.T_world_cam[:3, 3] + dist * ray
                pixel, _ = cam.project(p)
                q = cam.back_project(pixel, sample_depth(depth, pixel))[0]
                errors_m.append(np.linalg.norm(q - p))
                found += 1
    errors_mm = 1000 * np.array(errors_m)
    assert len(errors_mm) == 1000
    assert np.median(errors_mm) <= 1.0, np.median(errors_mm)
    assert np.percentile(errors_mm, 95) <= 3.0, np.percentile(errors_mm, 95)


def test_handle_keypoint_lands_on_its_nut(nut_scene) -> None:
    """In >= 99% of 200 resets where it is unoccluded, each nut's projected handle falls on that nut's pixels."""
    m, task = nut_scene.model, nut_scene.task
    d = mujoco.MjData(m)
    handles = [task.keypoint_index(f"{o.name}_handle") for o in task.objects]
    bodies = keypoint_body_ids(m, task)
    hits = trials = 0
    with CameraRenderer(m, task.camera.name, task.camera.width, task.camera.height) as renderer:
        for seed in range(200):
            nut_scene.reset(d, 1000 + seed)
            cam = nut_scene.camera_model(d)
            seg = renderer.segmentation_body(d)
            uv, z = cam.project(keypoints_world(m, d, task))
            # unoccluded: the nut is seen somewhere near its handle (the arm is parked at the top)
            near = keypoint_visibility(uv[handles], z[handles], bodies[handles], seg, window_px=3)
            for k, ok in zip(handles, near):
                if not ok:
                    continue
                trials += 1
                c, r = int(round(uv[k, 0])), int(round(uv[k, 1]))
                hits += int(seg[r, c] == bodies[k])
    assert trials >= 380
    assert hits / trials >= 0.99, (hits, trials)


def test_success_rule_matches_robosuite_definition(nut_scene) -> None:
    task = nut_scene.task
    peg1, peg2 = np.array([0.23, 0.1, 0.85]), np.array([0.23, -0.1, 0.85])
    targets = {"peg1": peg1, "peg2": peg2}
    on = {"SquareNut": peg1 + [0.01, -0.02, -0.02], "RoundNut": peg2 + [0, 0, -0.02]}
    far_gripper = np.array([0.0, 0.0, 1.2])
    def judge(objects, grip):
        return task.success.judge(WorldPoints(objects, targets, grip), task.table_top_z_m)

    assert all(judge(on, far_gripper).values())
    # gripper within 4 cm of a nut: not clear
    assert not judge(on, on["SquareNut"] + [0, 0, 0.04])["SquareNut"]
    # too high on the peg (z >= table + 5 cm)
    high = dict(on, RoundNut=peg2 + [0, 0, 0.03])
    assert not judge(high, far_gripper)["RoundNut"]
    # 3 cm off in x
    off = dict(on, SquareNut=peg1 + [0.031, 0, -0.02])
    assert not judge(off, far_gripper)["SquareNut"]


# -- errors -------------------------------------------------------------------


def _scene_copy(tmp_path, xml_edit=None, task_edit=None):
    xml = NUT_SCENE.read_text()
    task = json.loads(NUT_SCENE.with_suffix(".task.json").read_text())
    if xml_edit:
        xml = xml_edit(xml)
    if task_edit:
        task_edit(task)
    path = tmp_path / "scene.xml"
    path.write_text(xml)
    (tmp_path / "scene.task.json").write_text(json.dumps(task))
    return path


def test_missing_file(tmp_path) -> None:
    with pytest.raises(SceneNotFound, match="does not exist"):
        load(tmp_path / "nope.xml")


def test_malformed_mjcf_reports_line(tmp_path) -> None:
    path = _scene_copy(tmp_path, xml_edit=lambda x: x.replace("</worldbody>", "</worldbdy>", 1))
    with pytest.raises(MalformedScene, match=r"line \d+"):
        load(path)


def test_scene_without_perception_camera(tmp_path) -> None:
    import re

    path = _scene_copy(tmp_path, xml_edit=lambda x: re.sub(r'<camera name="hsim_perception"[^>]*/>', "", x))
    with pytest.raises(CameraNotFound, match="hsim_perception"):
        load(path)


def test_task_naming_missing_body(tmp_path) -> None:
    def edit(task):
        task["objects"][0]["body"] = "NoSuchNut_main"

    with pytest.raises(InvalidTask, match="NoSuchNut_main"):
        load(_scene_copy(tmp_path, task_edit=edit))


def test_target_offset_moves_a_place_and_is_refused_elsewhere(tmp_path) -> None:
    def offset(i, value):
        return lambda task: task["subtasks"][i].update(target_offset_m=value)

    scene = load(_scene_copy(tmp_path, task_edit=offset(1, [0.01, -0.02, 0.03])))
    place = scene.task.subtasks[1]
    assert place.primitive == "place"
    np.testing.assert_allclose(place.target_world_m(np.array([0.1, 0.2, 0.9])), [0.11, 0.18, 0.93])
    assert not any(scene.task.subtasks[0].target_offset_m)  # absent: the step acts at its keypoint
    with pytest.raises(InvalidTask, match="takes no target_offset_m"):
        load(_scene_copy(tmp_path, task_edit=offset(0, [0.0, 0.0, 0.01])))  # a pick
    with pytest.raises(InvalidTask, match="3 finite numbers"):
        load(_scene_copy(tmp_path, task_edit=offset(1, [0.0, 0.01])))


def test_contacts_are_body_pairs_and_a_grasp_needs_every_pad(nut_scene) -> None:
    from hsim.world.truth import contact_pairs

    model = nut_scene.model
    data = mujoco.MjData(model)
    nut_scene.reset(data, 0)
    for _ in range(50):
        mujoco.mj_step(model, data)
    pairs = contact_pairs(model, data)
    assert ("SquareNut_main", "table") in pairs and ("RoundNut_main", "table") in pairs
    assert all(a <= b for a, b in pairs)
    data.qpos[nut_scene.joint_qpos_adr(nut_scene.task.objects[0].joint) + 2] += 0.2  # lifted off the table
    mujoco.mj_forward(model, data)
    assert ("SquareNut_main", "table") not in contact_pairs(model, data)

    pads = ("pad_l", "pad_r")
    world = WorldPoints(objects={"A": np.zeros(3)}, bodies={}, grip_world_m=np.zeros(3),
                        contacts=frozenset({("A_main", "pad_l"), ("B_main", "pad_r")}),
                        object_bodies={"A": "A_main"}, finger_bodies=pads)
    assert world.touching("pad_l", "A_main") and world.touching("A_main", "pad_l")
    assert not world.grasped("A")  # one pad only
    both = WorldPoints(objects=world.objects, bodies={}, grip_world_m=world.grip_world_m,
                       contacts=world.contacts | {("A_main", "pad_r")}, object_bodies=world.object_bodies,
                       finger_bodies=pads)
    assert both.grasped("A")


def test_missing_task_file(tmp_path) -> None:
    shutil.copy(NUT_SCENE, tmp_path / "lonely.xml")
    with pytest.raises(SceneNotFound, match="task"):
        load(tmp_path / "lonely.xml")


@pytest.mark.parametrize(
    "make, needle",
    [
        (lambda tmp: tmp / "missing.xml", "does not exist"),
        (lambda tmp: _scene_copy(tmp, xml_edit=lambda x: x.replace("</worldbody>", "</worldbdy>", 1)), "line"),
        (lambda tmp: _scene_copy(tmp, task_edit=lambda t: t["keypoints"][2].update(body="peg9")), "peg9"),
    ],
)
def test_cli_errors_are_one_line(tmp_path, make, needle) -> None:
    path = make(tmp_path)
    proc = subprocess.run([sys.executable, "-m", "hsim", "scene", str(path)], capture_output=True, text=True)
    assert proc.returncode != 0
    err = proc.stderr.strip().splitlines()
    assert len(err) == 1 and needle in err[0] and "Traceback" not in proc.stderr


def test_cli_scene_json_and_render(tmp_path) -> None:
    out = tmp_path / "frame.png"
    proc = subprocess.run([sys.executable, "-m", "hsim", "scene", str(NUT_SCENE), "--json", "--render", str(out)],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    info = json.loads(proc.stdout)
    assert [s["name"] for s in info["subtasks"]][0] == "pick_SquareNut"
    assert len(info["keypoints"]) == 6 and out.stat().st_size > 1000


def _run_quiet_script(script) -> subprocess.CompletedProcess:
    """Run a Python script of the repository's; it must exit 0 and print nothing on stderr."""
    repo = NUT_SCENE.parents[1]
    proc = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, cwd=repo,
                          env={**os.environ, "PYTHONPATH": str(repo)}, timeout=120)
    assert proc.returncode == 0 and proc.stderr == "", proc.stderr[-2000:]
    return proc


def _renderer_stopped_by(patch: str, use: str, said: str) -> str:
    """A script that runs ``patch`` (it makes mujoco's GL code send SIGTERM from inside), then ``use`` (code that
    makes a 64x64 renderer of the nut assembly camera) under :func:`hsim.signals.stop_on_signals`, and prints
    ``said`` (an expression) once the stop has arrived."""
    return ("import os, signal\n"
            "from hsim.errors import SignalInterrupt\n"
            "from hsim.scene import load\n"
            "from hsim.signals import stop_on_signals\n"
            "from hsim.world.render import CameraRenderer\n"
            + patch +
            f"scene = load({str(NUT_SCENE)!r})\n"
            "stop_on_signals()\n"
            "try:\n"
            f"    {use}\n"
            "except SignalInterrupt:\n"
            f"    print({said})\n")


def test_a_stop_while_the_gl_context_is_made_arrives_after_it_and_prints_nothing(tmp_path) -> None:
    """A booting worker's SIGTERM that lands inside mujoco's GLContext constructor is held until the context
    is whole (the run's own stop then unwinds as usual); cut in two, the half-made context's finaliser printed
    "Exception ignored ... AttributeError: 'GLContext' object has no attribute '_context'" at exit."""
    script = tmp_path / "stopped.py"
    script.write_text(_renderer_stopped_by(
        "from mujoco.rendering.classic import gl_context\n"
        "made = []\n"
        "class Signalled(gl_context.GLContext):\n"
        "    def __init__(self, *args):\n"
        "        os.kill(os.getpid(), signal.SIGTERM)  # the stop, at the context's first instruction\n"
        "        super().__init__(*args)\n"
        "        made.append(self)\n"
        "gl_context.GLContext = Signalled\n",
        use="CameraRenderer(scene.model, scene.task.camera.name, 64, 64)",
        said="'stopped after', len(made), 'whole context'"))
    proc = _run_quiet_script(script)
    assert proc.stdout.strip() == "stopped after 1 whole context"


def test_a_stop_while_the_gl_context_is_freed_arrives_after_it_and_prints_nothing(tmp_path) -> None:
    """A stop (the parent's death, seen in a CI run) that lands inside mujoco's ``GLContext.free``, after the
    context is destroyed but before it is forgotten, is held until the close is whole; cut there, the renderer's
    finalisers destroyed the context a second time and printed two ignored ``EGLError: EGL_BAD_CONTEXT``."""
    script = tmp_path / "stopped.py"
    script.write_text(_renderer_stopped_by(
        "from mujoco.egl import egl_ext\n"
        "destroy = egl_ext.eglDestroyContext\n"
        "def signalled(*args):\n"
        "    done = destroy(*args)\n"
        "    os.kill(os.getpid(), signal.SIGTERM)  # the stop, once the context is gone\n"
        "    return done\n"
        "egl_ext.eglDestroyContext = signalled\n",
        use="CameraRenderer(scene.model, scene.task.camera.name, 64, 64).close()",
        said="'stopped after the close'"))
    proc = _run_quiet_script(script)
    assert proc.stdout.strip() == "stopped after the close"


def test_a_renderer_left_open_at_exit_prints_nothing(tmp_path) -> None:
    """A renderer never closed (one an exception's traceback holds, say) is closed before EGL's exit hook
    terminates the display: the process ends without an ignored EGLError traceback on stderr."""
    script = tmp_path / "left_open.py"
    script.write_text("from hsim.world.render import CameraRenderer\nfrom hsim.scene import load\n"
                      f"scene = load({str(NUT_SCENE)!r})\n"
                      "renderer = CameraRenderer(scene.model, scene.task.camera.name, 64, 64)\n"
                      "renderer.rgb(mujoco.MjData(scene.model))\n")
    script.write_text("import mujoco\n" + script.read_text())
    _run_quiet_script(script)
