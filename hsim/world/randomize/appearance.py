"""Writing one episode's drawn appearance into a compiled model: lights, surfaces, clutter, the camera's pose.

:func:`apply` restores the snapshotted defaults (:mod:`hsim.world.randomize.defaults`) and
writes an :class:`~hsim.world.randomize.draw.AppearanceSample`; it touches no physics
parameter of any body, joint or collision geom.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import mujoco
import numpy as np

from hsim.world.randomize.defaults import ModelDefaults, model_defaults, write_defaults
from hsim.world.randomize.draw import AppearanceSample, CameraSample, ClutterObject, LightSample, SurfaceSample
from hsim.world.randomize.handles import RandomizationHandles
from hsim.world.randomize.spec import TEXTURE_ORIGINAL, InvalidRandomization

_GREY_DEFAULT = np.array([0.5, 0.5, 0.5, 1.0], dtype=np.float32)  # geom rgba MuJoCo reads as "use the material's"


def _rgba_not_default(rgba: np.ndarray) -> np.ndarray:
    """MuJoCo draws a geom whose rgba is exactly (0.5, 0.5, 0.5, 1) in its material's colour: avoid that value."""
    rgba = np.asarray(rgba, dtype=np.float32).copy()
    if np.array_equal(rgba, _GREY_DEFAULT):
        rgba[0] = np.nextafter(np.float32(0.5), np.float32(1.0))
    return rgba


def _quat_from_mat(R: np.ndarray) -> np.ndarray:
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(R, dtype=float).reshape(9))
    return q


def _rotation(rotvec: Sequence[float]) -> np.ndarray:
    v = np.asarray(rotvec, dtype=float)
    angle = float(np.linalg.norm(v))
    q = np.array([1.0, 0.0, 0.0, 0.0])
    if angle > 0.0:
        q = np.concatenate([[math.cos(angle / 2)], math.sin(angle / 2) * v / angle])
    R = np.zeros(9)
    mujoco.mju_quat2Mat(R, q)
    return R.reshape(3, 3)


def apply(model: mujoco.MjModel, data: mujoco.MjData, handles: RandomizationHandles, drawn: AppearanceSample) -> None:
    """Write a sample into the model (restoring the defaults first, so it is idempotent), then ``mj_forward``.

    Writes light_diffuse/ambient/specular/dir/active and the headlight, geom_rgba and
    geom_matid of the surface geoms (and mat_specular of the groups' own materials), cam_mode/cam_pos/cam_quat of the moved camera,
    and body_pos/body_quat, geom_size/rgba/rbound/aabb of the clutter. Touches no
    physics parameter of any body, joint or collision geom. The layout part is not
    applied here (see :func:`widened_task`). Does not change qpos/qvel/ctrl.

    Raises:
        InvalidRandomization: the sample needs something the handles lack (more
            clutter or extra lights than prepared, an unprepared texture or group).
    """
    d = model_defaults(model, handles)
    write_defaults(model, d)
    mujoco.mj_forward(model, data)  # world poses of the camera and bodies as they are by default
    if drawn.light is not None:
        _apply_light(model, data, handles, d, drawn.light)
    if drawn.surfaces is not None:
        _apply_surfaces(model, d, drawn.surfaces)
    if drawn.clutter is not None:
        _apply_clutter(model, d, drawn.clutter)
    if drawn.camera is not None:
        _apply_camera(model, data, d, drawn.camera)
    mujoco.mj_forward(model, data)


def _apply_light(model: mujoco.MjModel, data: mujoco.MjData, h: RandomizationHandles, d: ModelDefaults,
                 s: LightSample) -> None:
    gain = s.intensity_scale * np.asarray(s.tint_rgb)
    if s.dirs_world is not None and len(s.dirs_world) != len(d.light_ids):
        raise InvalidRandomization(f"light sample has {len(s.dirs_world)} directions for {len(d.light_ids)} lights")
    for k, lid in enumerate(d.light_ids):
        for f in ("light_diffuse", "light_ambient", "light_specular"):
            getattr(model, f)[lid] = d.light[f][k] * gain
        if s.dirs_world is not None:
            R_body = data.xmat[model.light_bodyid[lid]].reshape(3, 3)
            model.light_dir[lid] = R_body.T @ np.asarray(s.dirs_world[k])
    if h.headlight:
        hl = model.vis.headlight
        hl.ambient[:] = d.headlight["ambient"] * gain  # type: ignore[operator]
        hl.diffuse[:] = d.headlight["diffuse"] * gain  # type: ignore[operator]
        hl.specular[:] = d.headlight["specular"] * gain  # type: ignore[operator]
    if len(s.extra) > len(d.spare_ids):
        raise InvalidRandomization(f"light sample has {len(s.extra)} extra lights; prepare_spec added {len(d.spare_ids)}")
    for e, lid in zip(s.extra, d.spare_ids):
        model.light_diffuse[lid], model.light_ambient[lid] = e.diffuse_rgb, e.ambient_rgb
        model.light_specular[lid] = e.specular_rgb
        model.light_dir[lid] = data.xmat[model.light_bodyid[lid]].reshape(3, 3).T @ np.asarray(e.dir_world)
        model.light_active[lid] = True


def _apply_surfaces(model: mujoco.MjModel, d: ModelDefaults, samples: tuple[SurfaceSample, ...]) -> None:
    for s in samples:
        if s.group not in d.geom_ids:
            raise InvalidRandomization(f"surface sample names group {s.group!r}, which prepare_spec did not see")
        ids = d.geom_ids[s.group]
        scale = np.asarray(s.rgb_scale, dtype=np.float32)
        own = d.material_ids[s.group]
        for k, gid in enumerate(ids):
            rgba0, mat0 = d.geom_rgba[s.group][k], int(d.geom_matid[s.group][k])
            if s.texture == TEXTURE_ORIGINAL:
                if mat0 >= 0:
                    key = f"{TEXTURE_ORIGINAL}:{mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_MATERIAL, mat0)}"
                    matid = own.get(key, -2)
                else:
                    matid = -1
                base = model.mat_rgba[mat0] if mat0 >= 0 and np.array_equal(rgba0, _GREY_DEFAULT) else rgba0
            else:
                matid, base = own.get(s.texture, -2), np.array([1.0, 1.0, 1.0, rgba0[3]], dtype=np.float32)
            if matid == -2:
                raise InvalidRandomization(f"surface sample uses texture {s.texture!r} for {s.group!r}, "
                                           "which prepare_spec did not add")
            model.geom_matid[gid] = matid
            model.geom_rgba[gid] = _rgba_not_default(np.concatenate([base[:3] * scale, base[3:]]))
            if s.specular is not None and matid >= 0:  # a material of the group's own
                model.mat_specular[matid] = s.specular


def _apply_clutter(model: mujoco.MjModel, d: ModelDefaults, objects: tuple[ClutterObject, ...]) -> None:
    if len(objects) > len(d.clutter_body_ids):
        raise InvalidRandomization(f"clutter sample has {len(objects)} objects; "
                                   f"prepare_spec added {len(d.clutter_body_ids)} slots")
    for obj, bodies, geoms in zip(objects, d.clutter_body_ids, d.clutter_geom_ids):
        if obj.shape not in bodies:
            raise InvalidRandomization(f"clutter sample has a {obj.shape!r}; prepare_spec added {sorted(bodies)}")
        b, g = bodies[obj.shape], geoms[obj.shape]
        model.body_pos[b] = obj.pos_m
        model.body_quat[b] = (math.cos(obj.yaw_rad / 2), 0.0, 0.0, math.sin(obj.yaw_rad / 2))
        sx, sy, sz = obj.size
        half = {"box": (sx, sy, sz), "cylinder": (sx, sx, sy), "sphere": (sx, sx, sx)}[obj.shape]
        model.geom_size[g] = obj.size
        model.geom_aabb[g] = (0.0, 0.0, 0.0, *half)
        model.geom_rbound[g] = float(np.linalg.norm(half)) if obj.shape != "sphere" else sx
        model.geom_rgba[g] = _rgba_not_default(np.array([*obj.rgb, 1.0]))


def _apply_camera(model: mujoco.MjModel, data: mujoco.MjData, d: ModelDefaults, s: CameraSample) -> None:
    c = d.cam_id
    if c < 0:
        raise InvalidRandomization("camera sample given, but prepare_spec saw no camera spec")
    p1 = data.cam_xpos[c] + np.asarray(s.translation_m)
    R1 = _rotation(s.rotation_vec_rad) @ data.cam_xmat[c].reshape(3, 3)
    b = int(model.cam_bodyid[c])
    R_b = data.xmat[b].reshape(3, 3)
    model.cam_mode[c] = mujoco.mjtCamLight.mjCAMLIGHT_FIXED
    model.cam_pos[c] = R_b.T @ (p1 - data.xpos[b])
    model.cam_quat[c] = _quat_from_mat(R_b.T @ R1)
