"""The pristine values of everything :func:`hsim.world.randomize.apply` overwrites, snapshotted per model.

The first apply (or :func:`restore`) on a model resolves the handles' names to ids and
copies the values it may write; every later apply writes those back first, so one
compiled model serves many episodes and no episode leaks into the next.
"""

from __future__ import annotations

import mujoco
import numpy as np

from hsim.world.randomize.handles import ModelDefaults, RandomizationHandles
from hsim.world.randomize.spec import InvalidRandomization


_LIGHT_FIELDS = ("light_diffuse", "light_ambient", "light_specular", "light_dir", "light_pos", "light_active")
_CLUTTER_GEOM_FIELDS = ("geom_size", "geom_rgba", "geom_rbound", "geom_aabb")


def _id(model: mujoco.MjModel, obj: mujoco.mjtObj, name: str, kind: str) -> int:
    i = mujoco.mj_name2id(model, obj, name)
    if i < 0:
        raise InvalidRandomization(f"the model has no {kind} {name!r}: compile it from the spec prepare_spec edited")
    return i


def model_defaults(model: mujoco.MjModel, h: RandomizationHandles) -> ModelDefaults:
    """The ids and pristine values for ``model``, snapshotted (and cached in ``h``) the first time it is seen."""
    cached = h._defaults.get(id(model))
    if cached is not None and cached[0] is model:
        return cached[1]
    L, G, B = mujoco.mjtObj.mjOBJ_LIGHT, mujoco.mjtObj.mjOBJ_GEOM, mujoco.mjtObj.mjOBJ_BODY
    light_ids = np.array([e if isinstance(e, int) else _id(model, L, e, "light") for e in h.lights], dtype=int)
    spare_ids = np.array([_id(model, L, n, "light") for n in h.spare_lights], dtype=int)
    all_l = np.concatenate([light_ids, spare_ids]).astype(int)
    geom_ids = {g: np.array([_id(model, G, n, "geom") for n in names], dtype=int) for g, names in h.surface_geoms.items()}
    cam_id = _id(model, mujoco.mjtObj.mjOBJ_CAMERA, h.camera, "camera") if h.camera is not None else -1
    cbody = [{s: _id(model, B, n, "body") for s, n in slot.items()} for slot in h.clutter_bodies]
    cgeom = [{s: int(model.body_geomadr[b]) for s, b in slot.items()} for slot in cbody]
    cb = np.array([b for slot in cbody for b in slot.values()], dtype=int)
    cg = np.array([g for slot in cgeom for g in slot.values()], dtype=int)
    material_ids = {g: {k: _id(model, mujoco.mjtObj.mjOBJ_MATERIAL, n, "material") for k, n in own.items()}
                    for g, own in h.surface_materials.items()}
    mats = np.array([i for own in material_ids.values() for i in own.values()], dtype=int)
    hl = model.vis.headlight
    d = ModelDefaults(
        light_ids=light_ids, spare_ids=spare_ids,
        light={f: getattr(model, f)[all_l].copy() for f in _LIGHT_FIELDS},
        headlight={"ambient": np.array(hl.ambient), "diffuse": np.array(hl.diffuse),
                   "specular": np.array(hl.specular), "active": int(hl.active)},
        geom_ids=geom_ids,
        material_ids=material_ids,
        mat={"ids": mats, "mat_specular": model.mat_specular[mats].copy()},
        geom_rgba={g: model.geom_rgba[ids].copy() for g, ids in geom_ids.items()},
        geom_matid={g: model.geom_matid[ids].copy() for g, ids in geom_ids.items()},
        cam_id=cam_id,
        cam=({"cam_mode": int(model.cam_mode[cam_id]), "cam_pos": model.cam_pos[cam_id].copy(),
              "cam_quat": model.cam_quat[cam_id].copy()} if cam_id >= 0 else {}),
        clutter_body_ids=cbody, clutter_geom_ids=cgeom,
        body={"ids": cb, "body_pos": model.body_pos[cb].copy(), "body_quat": model.body_quat[cb].copy()},
        geom={"ids": cg, **{f: getattr(model, f)[cg].copy() for f in _CLUTTER_GEOM_FIELDS}},
    )
    h._defaults[id(model)] = (model, d)
    return d


def write_defaults(model: mujoco.MjModel, d: ModelDefaults) -> None:
    """Put the snapshotted values back into ``model`` (no ``mj_forward``)."""
    all_l = np.concatenate([d.light_ids, d.spare_ids]).astype(int)
    for f, v in d.light.items():
        getattr(model, f)[all_l] = v
    hl = model.vis.headlight
    hl.ambient[:], hl.diffuse[:], hl.specular[:] = d.headlight["ambient"], d.headlight["diffuse"], d.headlight["specular"]
    hl.active = d.headlight["active"]
    for g, ids in d.geom_ids.items():
        model.geom_rgba[ids] = d.geom_rgba[g]
        model.geom_matid[ids] = d.geom_matid[g]
    if d.cam_id >= 0:
        for f, v in d.cam.items():
            getattr(model, f)[d.cam_id] = v
    for f in ("body_pos", "body_quat"):
        getattr(model, f)[d.body["ids"]] = d.body[f]
    for f in _CLUTTER_GEOM_FIELDS:
        getattr(model, f)[d.geom["ids"]] = d.geom[f]
    model.mat_specular[d.mat["ids"]] = d.mat["mat_specular"]


def restore(model: mujoco.MjModel, data: mujoco.MjData, handles: RandomizationHandles) -> None:
    """Put back every value :func:`apply` may have changed, as it was before the first apply."""
    write_defaults(model, model_defaults(model, handles))
    mujoco.mj_forward(model, data)
