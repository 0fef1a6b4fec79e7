"""Preparing a scene's MjSpec, before compiling, for what runtime randomisation writes.

:func:`prepare_spec` adds the elements a spec's kinds need (all named ``hsim_rand_*``,
appended after every existing element so no id of the scene changes) and returns the
:class:`RandomizationHandles` that :func:`hsim.world.randomize.apply` resolves in the
compiled model. Nothing added can touch, push or weigh on anything. The format of
the spec: `docs/randomization.md`.
"""

from __future__ import annotations

import fnmatch
import re
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import mujoco

from hsim.world.randomize.handles import RandomizationHandles
from hsim.world.randomize.spec import (
    TEXTURE_ORIGINAL,
    TEXTURE_PLAIN,
    ClutterSpec,
    InvalidRandomization,
    LightSpec,
    RandomizationSpec,
    SurfaceGroupSpec,
    SurfaceSpec,
)


MAX_GL_LIGHTS = 8  # the classic OpenGL renderer lights the scene with at most 8 lights (headlight included)
PREFIX = "hsim_rand_"  # every element prepare_spec adds is named with this prefix
PARKED_POS_M = (0.0, 0.0, -0.5)  # clutter not in use: under the floor, inside the scene's bounds
_COPIED_MATERIAL_ATTRS = ("emission", "specular", "shininess", "reflectance", "metallic", "roughness",
                          "texuniform", "texrepeat")
_CLUTTER_GEOM_TYPE = {"box": mujoco.mjtGeom.mjGEOM_BOX, "cylinder": mujoco.mjtGeom.mjGEOM_CYLINDER,
                      "sphere": mujoco.mjtGeom.mjGEOM_SPHERE}


def _safe(name: str) -> str:
    """``name`` with every character but letters, digits and '_' replaced by '_' (for added elements' names)."""
    return re.sub(r"[^A-Za-z0-9_]", "_", name)


def prepare_spec(spec: mujoco.MjSpec, randomization: RandomizationSpec) -> RandomizationHandles:
    """Add, before compiling, what runtime randomisation needs; check the names the spec uses.

    Adds (all named ``hsim_rand_*``, appended after every existing element so no id
    of the scene changes): inactive directional lights for the extra lights, in one
    static body; one texture per PNG and one material per (surface group, PNG); per
    clutter slot one static body per shape with one visual-only geom (group 1,
    ``contype = conaffinity = 0``, no mass), parked under the floor. Adds nothing for
    a kind the spec does not have. Nothing added can touch, push or weigh on anything.

    Raises:
        InvalidRandomization: a light, geom pattern, camera, clutter body or texture the
            spec names is not in the scene (or its files), or the spec was prepared already.
    """
    r = randomization
    if any(b.name.startswith(PREFIX) for b in spec.bodies) or any(m.name.startswith(PREFIX) for m in spec.materials):
        raise InvalidRandomization("this MjSpec was prepared for randomisation already")
    kw: dict[str, Any] = {}
    if r.light is not None:
        kw.update(lights=r.light.lights, headlight=r.light.headlight, spare_lights=_add_spare_lights(spec, r.light))
    if r.surfaces is not None:
        kw.update(_add_surface_materials(spec, r.surfaces))
    if r.camera is not None:
        if r.camera.name not in [c.name for c in spec.cameras]:
            raise InvalidRandomization(f"randomization.camera.name: the scene has no camera {r.camera.name!r}")
        kw.update(camera=r.camera.name)
    if r.clutter is not None:
        kw.update(clutter_bodies=_add_clutter_bodies(spec, r.clutter))
    return RandomizationHandles(**kw)


def _add_spare_lights(spec: mujoco.MjSpec, light: LightSpec) -> tuple[str, ...]:
    """Check the listed lights exist and the renderer can hold the extra ones; add those, inactive, in one body."""
    light_names = [lt.name for lt in spec.lights]
    for entry in light.lights:
        if isinstance(entry, int) and entry >= len(light_names):
            raise InvalidRandomization(f"randomization.light.lights: no light id {entry} "
                                       f"(the scene has {len(light_names)})")
        if isinstance(entry, str) and entry not in light_names:
            raise InvalidRandomization(f"randomization.light.lights: no light named {entry!r} "
                                       f"(lights: {[n or '<unnamed>' for n in light_names]}; an id works too)")
    n_extra = light.extra.count[1] if light.extra is not None else 0
    if len(light_names) + n_extra + 1 > MAX_GL_LIGHTS:
        raise InvalidRandomization(f"randomization.light.extra: {n_extra} extra lights on top of the scene's "
                                   f"{len(light_names)} and the headlight exceed the renderer's {MAX_GL_LIGHTS}")
    spare = []
    if n_extra:
        body = spec.worldbody.add_body(name=f"{PREFIX}lights")
        for i in range(n_extra):
            body.add_light(name=f"{PREFIX}light{i}", type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL, active=False,
                           castshadow=False, pos=[0.0, 0.0, 3.0], dir=[0.0, 0.0, -1.0],
                           diffuse=[0.0, 0.0, 0.0], ambient=[0.0, 0.0, 0.0], specular=[0.0, 0.0, 0.0])
            spare.append(f"{PREFIX}light{i}")
    return tuple(spare)


def _add_surface_materials(spec: mujoco.MjSpec, surfaces: SurfaceSpec) -> dict[str, Any]:
    """Each group's geoms and its own materials, one per texture choice: the handles' surface fields."""
    geom_names = [g.name for g in spec.geoms if g.name]
    adder = _MaterialAdder(spec)
    surface_geoms: dict[str, tuple[str, ...]] = {}
    materials: dict[str, dict[str, str]] = {}
    for g in surfaces.groups:
        matched = _matched_geoms(g, geom_names, surface_geoms)
        surface_geoms[g.name] = matched
        own: dict[str, str] = {}
        for t in g.textures:
            if t == TEXTURE_ORIGINAL:  # the group's copies of the scene materials its geoms use
                own.update(adder.copies_of_originals(g.name, matched))
            else:
                own[t] = adder.plain_or_textured(g.name, t, g.texrepeat)
        materials[g.name] = own
    return {"surface_geoms": surface_geoms, "surface_materials": materials}


def _matched_geoms(group: SurfaceGroupSpec, geom_names: list[str],
                   taken: Mapping[str, tuple[str, ...]]) -> tuple[str, ...]:
    """The scene geoms the group's patterns match, in pattern order; every pattern must match some geom,
    and no geom may be in a group already ``taken`` (group name -> its geoms)."""
    matched: list[str] = []
    for pat in group.geoms:
        hits = fnmatch.filter(geom_names, pat)
        if not hits:
            raise InvalidRandomization(f"randomization.surfaces.{group.name}.geoms: {pat!r} matches "
                                       "no geom of the scene")
        matched += [h for h in hits if h not in matched]
    for other, names in taken.items():
        both = sorted(set(names) & set(matched))
        if both:
            raise InvalidRandomization(f"randomization.surfaces.{group.name}.geoms: geom {both[0]!r} is in "
                                       f"group {other!r} too; a geom can be in one group only")
    return tuple(matched)


class _MaterialAdder:
    """Adds the surface groups' materials to an MjSpec, numbered in the order added, and one texture per PNG
    (shared by the groups), read from the scene's texture dir (MuJoCo's rule; an absolute texturedir wins)."""

    def __init__(self, spec: mujoco.MjSpec) -> None:
        self.spec = spec
        self.tex_dir = Path(spec.modelfiledir or ".") / spec.texturedir
        self.textures: dict[str, str] = {}  # PNG path -> added texture
        self.n_mat = 0

    def add(self, group: str, label: str, **attrs: Any) -> str:
        """Add one material named after the group and ``label``; its name."""
        mat = self.spec.add_material(name=f"{PREFIX}{group}_{_safe(label)}_{self.n_mat}", **attrs)
        self.n_mat += 1
        return mat.name

    def copies_of_originals(self, group: str, geoms: tuple[str, ...]) -> dict[str, str]:
        """For each scene material the geoms use, ``"original:<material>"`` -> the group's copy of it."""
        own: dict[str, str] = {}
        for orig in dict.fromkeys(self.spec.geom(n).material for n in geoms):
            if orig:
                src = self.spec.material(orig)
                copy = self.spec.material(self.add(group, orig, rgba=list(src.rgba)))
                for attr in _COPIED_MATERIAL_ATTRS:
                    setattr(copy, attr, getattr(src, attr))
                for role, tex in enumerate(src.textures):
                    copy.textures[role] = tex
                own[f"{TEXTURE_ORIGINAL}:{orig}"] = copy.name
        return own

    def plain_or_textured(self, group: str, texture: str, texrepeat: tuple[float, float]) -> str:
        """The group's material for "plain" (no texture) or a PNG path relative to the texture dir."""
        if texture != TEXTURE_PLAIN and texture not in self.textures:
            if not (self.tex_dir / texture).is_file():
                raise InvalidRandomization(f"randomization.surfaces.{group}.textures: {texture!r} is not a file "
                                           f"under {self.tex_dir} (e.g. 'textures/light-wood.png')")
            self.textures[texture] = f"{PREFIX}tex_{_safe(Path(texture).stem)}_{len(self.textures)}"
            tex = self.spec.add_texture(name=self.textures[texture], type=mujoco.mjtTexture.mjTEXTURE_2D, file=texture)
            tex.colorspace = mujoco.mjtColorSpace.mjCOLORSPACE_SRGB
        name = self.add(group, Path(texture).stem, texuniform=True, texrepeat=list(texrepeat),
                        specular=0.1, shininess=0.1, reflectance=0.0, rgba=[1.0, 1.0, 1.0, 1.0])
        if texture != TEXTURE_PLAIN:
            self.spec.material(name).textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = self.textures[texture]
        return name


def _add_clutter_bodies(spec: mujoco.MjSpec, clutter: ClutterSpec) -> tuple[Mapping[str, str], ...]:
    """Check the bodies clutter keeps clear of exist; add per slot one parked body per shape (one visual geom)."""
    body_names = {b.name for b in spec.bodies}
    for n in clutter.keep_clear_of:
        if n not in body_names:
            raise InvalidRandomization(f"randomization.clutter.keep_clear_of: the scene has no body {n!r}")
    slots = []
    for i in range(clutter.count[1]):
        slot = {}
        for shape in clutter.shapes:
            name = f"{PREFIX}clutter{i}_{shape}"
            body = spec.worldbody.add_body(name=name, pos=list(PARKED_POS_M))
            body.add_geom(name=f"{name}_geom", type=_CLUTTER_GEOM_TYPE[shape], size=[0.02, 0.02, 0.02], contype=0,
                          conaffinity=0, group=1, density=0.0, rgba=[0.5, 0.5, 0.5, 1.0])
            slot[shape] = name
        slots.append(slot)
    return tuple(slots)
