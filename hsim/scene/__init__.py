"""Scene loading and reset: MJCF + task data -> a compiled model ready to run.

``load(path)`` compiles ``scenes/<name>.xml`` with its assets resolved from the
installed robosuite package, reads ``scenes/<name>.task.json`` beside it, and
checks that every body, site, joint, actuator and camera the task names is in
the model. ``Scene.reset(data, seed)`` samples robosuite's randomised placement
reproducibly and lets the objects settle on the table.
"""

from __future__ import annotations

import importlib.util
import os
import re
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import mujoco
import numpy as np

from hsim.errors import CameraNotFound, MalformedScene, SceneNotFound
from hsim.world.placement import Placement, sample_placement, yaw_quat_wxyz
from hsim.world.task import Task, load_task, task_path_for
from hsim.scene.model_cache import compile_cached, spec_key
from hsim.scene.validation import validate_task
from perception.geometry.camera import CameraModel, T_world_cam_from_mujoco, intrinsics_from_fovy

if TYPE_CHECKING:
    from hsim.world.randomize import AppearanceSample, RandomizationSpec

SETTLE_S = 0.3  # physics time the objects get to come to rest after placement


def robosuite_assets_dir() -> Path:
    """robosuite's ``models/assets`` folder, found without importing robosuite."""
    spec = importlib.util.find_spec("robosuite")
    if spec is None or spec.origin is None:
        raise SceneNotFound("robosuite is not installed: the scenes' meshes and textures come from it (pip install robosuite==1.5.1)")
    return Path(spec.origin).parent / "models" / "assets"


def load_spec(path: Path) -> mujoco.MjSpec:
    """Parse a scene's MJCF with its mesh and texture folders set to robosuite's assets."""
    try:
        spec = mujoco.MjSpec.from_file(str(path))
    except ValueError as exc:
        raise MalformedScene(f"{path}: {_first_line(str(exc))}") from None
    assets = str(robosuite_assets_dir()) + os.sep
    spec.meshdir = assets
    spec.texturedir = assets
    return spec


def _compile(path: Path, randomization: RandomizationSpec | None = None) -> tuple[mujoco.MjModel, Any]:
    """The compiled model, and the randomisation's handles when one is given (its spare elements added)."""
    spec = load_spec(path)
    handles, prepared = None, b""
    if randomization is not None:
        from hsim.world.randomize import prepare, prepare_spec

        handles = prepare_spec(spec, randomization)
        prepared = repr(randomization).encode() + Path(prepare.__file__).read_bytes()
    try:
        return compile_cached(spec, spec_key(spec, path, prepared)), handles
    except ValueError as exc:
        raise MalformedScene(f"{path}: cannot compile: {_first_line(str(exc))}") from None


def _first_line(msg: str) -> str:
    """MuJoCo's (multi-line) parse or compile error as one line, keeping its line number."""
    lines = [ln.strip() for ln in msg.strip().splitlines() if ln.strip()]
    if not lines:
        return "unknown MuJoCo error"
    text = " ".join(lines)
    tinyxml = re.search(r"Error=(\w+).*Line number=(\d+)(?::\s*(.*))?", text)
    if tinyxml:  # "XML parse error 14: Error=XML_ERROR_MISMATCHED_ELEMENT ... Line number=3: XMLElement name=body"
        detail = f" ({tinyxml.group(3).strip()})" if tinyxml.group(3) else ""
        return f"malformed XML at line {tinyxml.group(2)}: {tinyxml.group(1)}{detail}"
    return text


@dataclass
class Scene:
    """A compiled scene and its task.

    Attributes:
        path: the MJCF file.
        model: the compiled MuJoCo model.
        task: the task data.
        randomization: the scene changes drawn at every episode's reset (:mod:`hsim.world.randomize`), or None.
        handles: what the randomisation added to the model (spare lights, materials, clutter).
    """

    path: Path
    model: mujoco.MjModel
    task: Task
    randomization: RandomizationSpec | None = None
    handles: Any = None

    # -- ids -----------------------------------------------------------------
    def body_id(self, name: str) -> int:
        return mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, name)

    def site_id(self, name: str) -> int:
        return mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_SITE, name)

    def joint_qpos_adr(self, name: str) -> int:
        return int(self.model.jnt_qposadr[mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_JOINT, name)])

    def joint_dof_adr(self, name: str) -> int:
        return int(self.model.jnt_dofadr[mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_JOINT, name)])

    @property
    def arm_qpos_adr(self) -> np.ndarray:
        return np.array([self.joint_qpos_adr(j) for j in self.task.robot.arm_joints])

    @property
    def arm_dof_adr(self) -> np.ndarray:
        return np.array([self.joint_dof_adr(j) for j in self.task.robot.arm_joints])

    def camera_names(self) -> list[str]:
        return [mujoco.mj_id2name(self.model, mujoco.mjtObj.mjOBJ_CAMERA, i) for i in range(self.model.ncam)]

    def camera_model(self, data: mujoco.MjData, name: str | None = None, width_px: int | None = None,
                     height_px: int | None = None) -> CameraModel:
        """The analytic camera model of a scene camera (default: the perception camera)."""
        name = name or self.task.camera.name
        cid = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_CAMERA, name)
        if cid < 0:
            raise CameraNotFound(f"{self.path}: no camera {name!r}")
        w = width_px or self.task.camera.width
        h = height_px or self.task.camera.height
        return CameraModel(
            K=intrinsics_from_fovy(float(self.model.cam_fovy[cid]), w, h),
            T_world_cam=T_world_cam_from_mujoco(data.cam_xpos[cid], data.cam_xmat[cid]),
            width_px=w, height_px=h, name=name, source="analytic",
        )

    # -- reset -----------------------------------------------------------------
    def sample_placements(self, seed: int) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """robosuite's UniformRandomSampler, object by object, reproducible by seed (:mod:`hsim.world.placement`).

        Returns:
            object name -> (pos (3,) metres world, quat (4,) wxyz).
        """
        return sample_placement(self.task, seed).objects

    def reset_episode(self, data: mujoco.MjData, seed: int) -> tuple[AppearanceSample | None, Placement]:
        """An episode's reset: :meth:`reset`, with the scene's randomisation drawn from ``seed`` and applied
        when it has one; what was drawn (the randomisation, None without one, and the placement), so that the
        log can record it."""
        if self.randomization is None:
            return None, self.reset(data, seed)
        from hsim.world.randomize import reset_randomized

        return reset_randomized(replace(self, randomization=None), data, self.handles, self.randomization, seed)

    def reset(self, data: mujoco.MjData, seed: int) -> Placement:
        """Robot to its initial posture, fixtures (pegs) and objects to a fresh placement, settled on the table.

        A fixture keeps its compiled height; its x, y and yaw about world z are the placement's (written to
        the model, which every episode's reset writes again). Returns the placement."""
        mujoco.mj_resetData(self.model, data)
        placement = sample_placement(self.task, seed)
        for f in self.task.fixtures:
            bid = self.body_id(f.body)
            xy, yaw = placement.fixtures[f.name]
            self.model.body_pos[bid, :2] = xy
            self.model.body_quat[bid] = yaw_quat_wxyz(yaw)
        qadr = self.arm_qpos_adr
        q0 = np.array(self.task.robot.init_qpos)
        data.qpos[qadr] = q0
        for obj, (pos, quat) in placement.objects.items():
            adr = self.joint_qpos_adr(self.task.object(obj).joint)
            data.qpos[adr : adr + 3] = pos
            data.qpos[adr + 3 : adr + 7] = quat
        # Let the objects fall the sampler's z offset and come to rest, holding the arm still.
        vadr = self.arm_dof_adr
        for _ in range(int(round(SETTLE_S / self.model.opt.timestep))):
            data.qpos[qadr] = q0
            data.qvel[vadr] = 0.0
            mujoco.mj_step(self.model, data)
        data.qpos[qadr] = q0
        data.qvel[:] = 0.0
        data.time = 0.0
        mujoco.mj_forward(self.model, data)
        return placement


def load(path: str | Path, task_path: str | Path | None = None,
         randomization: RandomizationSpec | None = None) -> Scene:
    """Compile a scene and read its task; check that they agree.

    With ``randomization``, the model also holds what the randomisation needs at reset
    (:func:`hsim.world.randomize.prepare_spec`) and :meth:`Scene.reset_episode` draws it.

    Raises:
        SceneNotFound: the MJCF or task file does not exist.
        MalformedScene: MuJoCo cannot parse or compile the MJCF (its message, with the line).
        CameraNotFound / InvalidTask: the task names something the scene lacks.
    """
    path = Path(path)
    if not path.is_file():
        raise SceneNotFound(f"scene file {path} does not exist (try scenes/nut_assembly.xml)")
    model, handles = _compile(path, randomization)
    task = load_task(task_path if task_path is not None else task_path_for(path))
    validate_task(task, model, path)
    from hsim.world.truth import fixture_apart_pairs, fixture_tops, rigid_keypoint_pairs

    task = replace(task, rigid_pairs=rigid_keypoint_pairs(model, task), apart_pairs=fixture_apart_pairs(model, task),
                   fixture_tops=fixture_tops(model, task))
    return Scene(path=path, model=model, task=task, randomization=randomization, handles=handles)
