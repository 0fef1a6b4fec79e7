"""Scene randomisation as data: light, surfaces, camera, clutter and layout, drawn per episode.

A :class:`RandomizationSpec` holds *ranges*; :func:`sample` draws one episode's
values from them, reproducibly from the episode seed; :func:`apply` writes the
drawn values into a compiled model. Nothing here changes the dynamics of the
robot or of the task's objects: lights, colours, materials, the camera and
visual-only clutter (``contype = conaffinity = 0``, no mass, no joints) are
all that change. The one exception is ``layout``, which widens the task's
placement ranges: it changes where :meth:`hsim.scene.Scene.reset` puts the
objects (a sampling change, see :func:`widened_task`), never how they move.

Life cycle (one model can serve many episodes; :func:`apply` restores the
defaults it snapshotted before it writes, so episodes never leak into each
other)::

    spec = hsim.scene.load_spec(path)
    handles = prepare_spec(spec, randomization)   # before compiling: spare lights,
    model = spec.compile()                        #   textures, parked clutter bodies
    data = mujoco.MjData(model)
    drawn, placement = reset_randomized(Scene(path, model, task), data, handles, randomization, seed)
    ...                                           # or by hand: sample_layout -> widened_task
    restore(model, data, handles)                 #   -> Scene.reset -> sample -> apply

Random streams: every kind draws from its own generator
``np.random.default_rng([seed, 0xA77, k])`` (k = 1 light, 2 surfaces, with the
group name's CRC-32 appended, 3 camera, 4 clutter, 5 layout), so it never shares
a stream with the placement sampler (``default_rng(seed)``) and adding one kind
to a spec does not change what the others draw.

The format (JSON; every key optional unless marked; a range is ``[min, max]``,
min <= max, a fixed value is ``[a, a]``; an RGB range is
``[[r, g, b]_min, [r, g, b]_max]``; all numbers finite; unknown keys are errors)::

    {
      "light": {
        "lights": [0],                    # scene lights to vary: MJCF names or model ids (required)
        "headlight": true,                # scale/tint the headlight as well (default true)
        "intensity_scale": [0.3, 1.5],    # x today's diffuse, ambient and specular; one draw
                                          #   shared by the listed lights and the headlight, 0..5
        "tint_rgb": [[0.8, 0.8, 0.8], [1, 1, 1]],  # per-channel multiplier, 0..1 (one draw)
        "elevation_deg": [0, 90],         # where each listed light shines FROM, above the
        "azimuth_deg": [-180, 180],       #   horizon / about world z from +x; area-uniform on
                                          #   that patch of the upper hemisphere; one draw per
                                          #   listed light; both or neither (neither: keep dir)
        "extra": {                        # additional directional lights (no shadows)
          "count": [0, 1],                # integers, 0..4; prepare_spec adds max of them
          "diffuse": [0.1, 0.5],          # grey level 0..1 (x tint); "ambient", "specular"
          "ambient": [0, 0], "specular": [0, 0],   #   likewise, default [0, 0]
          "tint_rgb": [[1, 1, 1], [1, 1, 1]],
          "elevation_deg": [10, 90], "azimuth_deg": [-180, 180]   # required
        }
      },
      "surfaces": {                       # named groups of geoms, each drawn independently
        "table": {
          "geoms": ["table_visual"],      # geom names or fnmatch patterns ("wall_*_visual"),
                                          #   each must match a geom of the scene (required)
          "albedo": [0.05, 0.9],          # grey multiplier of the surface colour, 0..1
          "tint_rgb": [[1, 1, 1], [1, 1, 1]],      # per-channel multiplier, 0..1
          "textures": ["original", "plain", "textures/light-wood.png"],  # one picked uniformly:
                                          #   "original" (the scene's material), "plain" (no
                                          #   texture: colour = albedo x tint), or a PNG path
                                          #   relative to the scene's texture dir (robosuite's
                                          #   models/assets); default ["original"]
          "texrepeat": [2, 2],            # repeats per metre of the added textures (default 2 2)
          "specular": [0, 0.2]            # the material's specular, 0..1 (default: as it is; the
        }                                 #   added materials have 0.1): a low albedo looks dark
                                          #   only when the specular sheen is low too
      },
      "camera": {
        "name": "hsim_perception",        # the camera to move (required)
        "translation_m": [0, 0.03],       # distance moved, 0..0.5 m, direction uniform on the sphere
        "rotation_deg": [0, 3]            # angle turned, 0..45 deg, about a uniform random axis
      },                                  # a moved camera gets a fixed pose (mode "fixed")
      "clutter": {                        # visual-only objects standing on a surface
        "count": [0, 3],                  # integers, 0..16; prepare_spec adds max of them
        "shapes": ["box", "cylinder", "sphere"],   # picked uniformly (default all three)
        "size_m": [0.02, 0.08],           # every full extent: box edges, cylinder diameter and
                                          #   height, sphere diameter; each drawn, 0.005..0.5 m
        "rgb": [[0, 0, 0], [1, 1, 1]],    # colour, 0..1 (default the full cube)
        "region_xy_m": [[-0.35, -0.35], [0.35, 0.35]],   # world xy box the footprint stays in
        "surface_z_m": 0.82,              # world z of the surface they stand on (required)
        "clearance_m": 0.12,              # xy gap from the footprint's edge to each body below
        "keep_clear_of": ["SquareNut_main", "RoundNut_main", "peg1", "peg2"]  # body names
      },
      "layout": {                         # placement ranges wider on each side (a sampling change)
        "objects": ["SquareNut", "RoundNut"],   # task object names (default: every object)
        "widen_x_m": [0, 0.05],           # metres added on each side of x_range_m, 0..1; one draw
        "widen_y_m": [0, 0.05]            #   per episode, shared by the listed objects
      }
    }

Each group draws on materials of its own (prepare_spec copies the scene's
materials for "original"), so changing one group never changes another geom.

Clutter objects keep ``clearance_m`` between the edge of their xy footprint (a
circle) and the xy position of every ``keep_clear_of`` body, and do not overlap
each other; an object with no such spot in 200 tries is left out, so the drawn
count is an upper bound. ``sample`` takes those bodies' xy positions as an
argument (after the reset has placed the objects), which keeps it pure.

A variants file (``scenes/<scene>.variants.json``, :func:`load_variants`) names
specs for robustness runs: ``{"variants": {"dim_moved_light": {...}, ...}}``.
"""

from __future__ import annotations

import fnmatch
import json
import math
import re
import zlib
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

import mujoco
import numpy as np

from hsim.errors import InvalidTask

if TYPE_CHECKING:
    from hsim.task import Task


class ResettableScene(Protocol):
    """What an episode's randomised reset needs of a scene (:class:`hsim.scene.Scene`, a dataclass)."""

    task: Task
    model: mujoco.MjModel

    def reset(self, data: mujoco.MjData, seed: int) -> Any: ...

    def body_id(self, name: str) -> int: ...

Range = tuple[float, float]
RGB = tuple[float, float, float]
RGBRange = tuple[RGB, RGB]

STREAM_TAG = 0xA77  # second word of every randomisation seed: never the placement sampler's stream
_STREAM = {"light": 1, "surfaces": 2, "camera": 3, "clutter": 4, "layout": 5}
CLUTTER_SHAPES = ("box", "cylinder", "sphere")
TEXTURE_ORIGINAL = "original"
TEXTURE_PLAIN = "plain"
MAX_EXTRA_LIGHTS = 4
MAX_CLUTTER = 16
MAX_GL_LIGHTS = 8  # the classic OpenGL renderer lights the scene with at most 8 lights (headlight included)
CLUTTER_TRIES = 200
PREFIX = "hsim_rand_"  # every element prepare_spec adds is named with this prefix
PARKED_POS_M = (0.0, 0.0, -0.5)  # clutter not in use: under the floor, inside the scene's bounds
_GREY_DEFAULT = np.array([0.5, 0.5, 0.5, 1.0], dtype=np.float32)  # geom rgba MuJoCo reads as "use the material's"
_NAME_RE = re.compile(r"^[A-Za-z0-9_]+$")


class InvalidRandomization(InvalidTask):
    """A randomisation spec or variants file is malformed, or names something the scene lacks."""


# -- the spec ------------------------------------------------------------------------------


@dataclass(frozen=True)
class ExtraLightSpec:
    """Additional directional lights: ``count`` integers; intensities 0..1; angles in degrees."""

    count: tuple[int, int]
    diffuse: Range
    ambient: Range
    specular: Range
    tint_rgb: RGBRange
    elevation_deg: Range
    azimuth_deg: Range


@dataclass(frozen=True)
class LightSpec:
    """The scene's lighting as a whole: one intensity scale and tint, one direction per listed light.

    Attributes:
        lights: scene lights to vary, MJCF names or model light ids.
        headlight: scale and tint the headlight too.
        intensity_scale: multiplier of today's diffuse, ambient and specular.
        tint_rgb: per-channel multiplier range.
        elevation_deg / azimuth_deg: where each listed light shines from (None: keep its direction).
        extra: additional lights, or None.
    """

    lights: tuple[str | int, ...]
    headlight: bool
    intensity_scale: Range
    tint_rgb: RGBRange
    elevation_deg: Range | None
    azimuth_deg: Range | None
    extra: ExtraLightSpec | None


@dataclass(frozen=True)
class SurfaceGroupSpec:
    """One named group of geoms sharing a drawn texture and colour."""

    name: str
    geoms: tuple[str, ...]
    albedo: Range
    tint_rgb: RGBRange
    textures: tuple[str, ...]
    texrepeat: tuple[float, float]
    specular: Range | None = None


@dataclass(frozen=True)
class SurfaceSpec:
    groups: tuple[SurfaceGroupSpec, ...]


@dataclass(frozen=True)
class CameraJitterSpec:
    """Move ``name`` by a distance in ``translation_m`` (metres) and turn it by ``rotation_deg``."""

    name: str
    translation_m: Range
    rotation_deg: Range


@dataclass(frozen=True)
class ClutterSpec:
    """Visual-only objects on a surface; sizes and positions in metres, world frame."""

    count: tuple[int, int]
    shapes: tuple[str, ...]
    size_m: Range
    rgb: RGBRange
    region_xy_m: tuple[tuple[float, float], tuple[float, float]]
    surface_z_m: float
    clearance_m: float
    keep_clear_of: tuple[str, ...]


@dataclass(frozen=True)
class LayoutSpec:
    """Placement ranges widened on each side by a drawn amount (metres); ``objects`` None: all."""

    objects: tuple[str, ...] | None
    widen_x_m: Range
    widen_y_m: Range


@dataclass(frozen=True)
class RandomizationSpec:
    """What may change per episode; a kind left None does not change."""

    light: LightSpec | None = None
    surfaces: SurfaceSpec | None = None
    camera: CameraJitterSpec | None = None
    clutter: ClutterSpec | None = None
    layout: LayoutSpec | None = None


# -- parsing and validation ------------------------------------------------------------------


def _fail(where: str, msg: str) -> InvalidRandomization:
    return InvalidRandomization(f"{where}: {msg}")


def _table(raw: Any, where: str, allowed: Sequence[str], required: Sequence[str] = ()) -> dict[str, Any]:
    if not isinstance(raw, Mapping):
        raise _fail(where, f"expected an object, got {raw!r}")
    unknown = [k for k in raw if k not in allowed]
    if unknown:
        raise _fail(where, f"unknown field {unknown[0]!r} (known: {', '.join(allowed)})")
    for k in required:
        if k not in raw:
            raise _fail(where, f"missing field {k!r}")
    return dict(raw)


def _number(v: Any, where: str) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise _fail(where, f"expected a number, got {v!r}")
    f = float(v)
    if not math.isfinite(f):
        raise _fail(where, f"must be finite, got {v!r}")
    return f


def _range(v: Any, where: str, lo: float, hi: float) -> Range:
    if not isinstance(v, (list, tuple)) or len(v) != 2:
        raise _fail(where, f"expected a range [min, max], got {v!r}")
    a, b = _number(v[0], where), _number(v[1], where)
    if a > b:
        raise _fail(where, f"range {list(v)!r} has min > max")
    if a < lo or b > hi:
        raise _fail(where, f"range {list(v)!r} is outside [{lo:g}, {hi:g}]")
    return a, b


def _int_range(v: Any, where: str, lo: int, hi: int) -> tuple[int, int]:
    if (not isinstance(v, (list, tuple)) or len(v) != 2
            or any(isinstance(x, bool) or not isinstance(x, int) for x in v)):
        raise _fail(where, f"expected an integer range [min, max], got {v!r}")
    a, b = int(v[0]), int(v[1])
    if a > b:
        raise _fail(where, f"range {list(v)!r} has min > max")
    if a < lo or b > hi:
        raise _fail(where, f"range {list(v)!r} is outside [{lo}, {hi}]")
    return a, b


def _rgb_range(v: Any, where: str) -> RGBRange:
    if (not isinstance(v, (list, tuple)) or len(v) != 2
            or any(not isinstance(c, (list, tuple)) or len(c) != 3 for c in v)):
        raise _fail(where, f"expected [[r, g, b] min, [r, g, b] max], got {v!r}")
    lo = tuple(_number(x, where) for x in v[0])
    hi = tuple(_number(x, where) for x in v[1])
    for a, b in zip(lo, hi):
        if a > b:
            raise _fail(where, f"range {v!r} has min > max")
        if a < 0.0 or b > 1.0:
            raise _fail(where, f"range {v!r} is outside [0, 1]")
    return lo, hi  # type: ignore[return-value]


def _names(v: Any, where: str, *, allow_int: bool = False, allow_empty: bool = False) -> tuple[Any, ...]:
    if not isinstance(v, (list, tuple)) or (not v and not allow_empty):
        raise _fail(where, f"expected a {'' if allow_empty else 'non-empty '}list of names, got {v!r}")
    out: list[Any] = []
    for x in v:
        if allow_int and isinstance(x, int) and not isinstance(x, bool):
            if x < 0:
                raise _fail(where, f"light id {x!r} is negative")
        elif not isinstance(x, str) or not x:
            raise _fail(where, f"expected {'a name or an id' if allow_int else 'a name'}, got {x!r}")
        if x in out:
            raise _fail(where, f"{x!r} is listed twice")
        out.append(x)
    return tuple(out)


def _bool(v: Any, where: str) -> bool:
    if not isinstance(v, bool):
        raise _fail(where, f"expected true or false, got {v!r}")
    return v


_WHITE: RGBRange = ((1.0, 1.0, 1.0), (1.0, 1.0, 1.0))


def _angles(d: dict[str, Any], where: str) -> tuple[Range | None, Range | None]:
    if ("elevation_deg" in d) != ("azimuth_deg" in d):
        raise _fail(where, "give both elevation_deg and azimuth_deg, or neither")
    if "elevation_deg" not in d:
        return None, None
    el = _range(d["elevation_deg"], f"{where}.elevation_deg", 0.0, 90.0)
    az = _range(d["azimuth_deg"], f"{where}.azimuth_deg", -360.0, 720.0)
    if az[1] - az[0] > 360.0:
        raise _fail(f"{where}.azimuth_deg", f"range {list(d['azimuth_deg'])!r} spans more than 360 degrees")
    return el, az


def _light(raw: Any, where: str) -> LightSpec:
    d = _table(raw, where, ("lights", "headlight", "intensity_scale", "tint_rgb", "elevation_deg",
                            "azimuth_deg", "extra"), required=("lights",))
    el, az = _angles(d, where)
    extra = None
    if "extra" in d:
        w = f"{where}.extra"
        e = _table(d["extra"], w, ("count", "diffuse", "ambient", "specular", "tint_rgb", "elevation_deg",
                                   "azimuth_deg"), required=("count", "diffuse", "elevation_deg", "azimuth_deg"))
        eel, eaz = _angles(e, w)
        assert eel is not None and eaz is not None
        extra = ExtraLightSpec(
            count=_int_range(e["count"], f"{w}.count", 0, MAX_EXTRA_LIGHTS),
            diffuse=_range(e["diffuse"], f"{w}.diffuse", 0.0, 1.0),
            ambient=_range(e.get("ambient", [0.0, 0.0]), f"{w}.ambient", 0.0, 1.0),
            specular=_range(e.get("specular", [0.0, 0.0]), f"{w}.specular", 0.0, 1.0),
            tint_rgb=_rgb_range(e["tint_rgb"], f"{w}.tint_rgb") if "tint_rgb" in e else _WHITE,
            elevation_deg=eel, azimuth_deg=eaz,
        )
    return LightSpec(
        lights=_names(d["lights"], f"{where}.lights", allow_int=True, allow_empty=True),
        headlight=_bool(d.get("headlight", True), f"{where}.headlight"),
        intensity_scale=_range(d.get("intensity_scale", [1.0, 1.0]), f"{where}.intensity_scale", 0.0, 5.0),
        tint_rgb=_rgb_range(d["tint_rgb"], f"{where}.tint_rgb") if "tint_rgb" in d else _WHITE,
        elevation_deg=el, azimuth_deg=az, extra=extra,
    )


def _surfaces(raw: Any, where: str) -> SurfaceSpec:
    if not isinstance(raw, Mapping) or not raw:
        raise _fail(where, f"expected an object of named surface groups, got {raw!r}")
    groups = []
    for name, g in raw.items():
        w = f"{where}.{name}"
        if not isinstance(name, str) or not _NAME_RE.match(name):
            raise _fail(where, f"group name {name!r} must be letters, digits and '_'")
        d = _table(g, w, ("geoms", "albedo", "tint_rgb", "textures", "texrepeat", "specular"), required=("geoms",))
        textures = _names(d.get("textures", [TEXTURE_ORIGINAL]), f"{w}.textures")
        for t in textures:
            if t not in (TEXTURE_ORIGINAL, TEXTURE_PLAIN) and not t.lower().endswith(".png"):
                raise _fail(f"{w}.textures", f"{t!r} is neither 'original', 'plain' nor a .png path")
        rep = d.get("texrepeat", [2.0, 2.0])
        if not isinstance(rep, (list, tuple)) or len(rep) != 2:
            raise _fail(f"{w}.texrepeat", f"expected [x, y], got {rep!r}")
        texrepeat = (_number(rep[0], f"{w}.texrepeat"), _number(rep[1], f"{w}.texrepeat"))
        if min(texrepeat) <= 0.0:
            raise _fail(f"{w}.texrepeat", f"must be positive, got {rep!r}")
        groups.append(SurfaceGroupSpec(
            name=name, geoms=_names(d["geoms"], f"{w}.geoms"),
            albedo=_range(d.get("albedo", [1.0, 1.0]), f"{w}.albedo", 0.0, 1.0),
            tint_rgb=_rgb_range(d["tint_rgb"], f"{w}.tint_rgb") if "tint_rgb" in d else _WHITE,
            textures=textures, texrepeat=texrepeat,
            specular=_range(d["specular"], f"{w}.specular", 0.0, 1.0) if "specular" in d else None,
        ))
    return SurfaceSpec(groups=tuple(groups))


def _camera(raw: Any, where: str) -> CameraJitterSpec:
    d = _table(raw, where, ("name", "translation_m", "rotation_deg"), required=("name",))
    if not isinstance(d["name"], str) or not d["name"]:
        raise _fail(f"{where}.name", f"expected a camera name, got {d['name']!r}")
    return CameraJitterSpec(
        name=d["name"],
        translation_m=_range(d.get("translation_m", [0.0, 0.0]), f"{where}.translation_m", 0.0, 0.5),
        rotation_deg=_range(d.get("rotation_deg", [0.0, 0.0]), f"{where}.rotation_deg", 0.0, 45.0),
    )


def _clutter(raw: Any, where: str) -> ClutterSpec:
    d = _table(raw, where, ("count", "shapes", "size_m", "rgb", "region_xy_m", "surface_z_m", "clearance_m",
                            "keep_clear_of"), required=("count", "size_m", "region_xy_m", "surface_z_m"))
    shapes = _names(d.get("shapes", list(CLUTTER_SHAPES)), f"{where}.shapes")
    for s in shapes:
        if s not in CLUTTER_SHAPES:
            raise _fail(f"{where}.shapes", f"unknown shape {s!r} (known: {', '.join(CLUTTER_SHAPES)})")
    reg = d["region_xy_m"]
    w = f"{where}.region_xy_m"
    if (not isinstance(reg, (list, tuple)) or len(reg) != 2
            or any(not isinstance(c, (list, tuple)) or len(c) != 2 for c in reg)):
        raise _fail(w, f"expected [[x_min, y_min], [x_max, y_max]], got {reg!r}")
    (x0, y0), (x1, y1) = ((_number(a, w), _number(b, w)) for a, b in reg)
    if x0 > x1 or y0 > y1:
        raise _fail(w, f"{reg!r} has min > max")
    clearance = _number(d.get("clearance_m", 0.0), f"{where}.clearance_m")
    if clearance < 0.0:
        raise _fail(f"{where}.clearance_m", f"must be >= 0, got {d['clearance_m']!r}")
    return ClutterSpec(
        count=_int_range(d["count"], f"{where}.count", 0, MAX_CLUTTER),
        shapes=shapes,
        size_m=_range(d["size_m"], f"{where}.size_m", 0.005, 0.5),
        rgb=_rgb_range(d["rgb"], f"{where}.rgb") if "rgb" in d else ((0.0, 0.0, 0.0), (1.0, 1.0, 1.0)),
        region_xy_m=((x0, y0), (x1, y1)),
        surface_z_m=_number(d["surface_z_m"], f"{where}.surface_z_m"),
        clearance_m=clearance,
        keep_clear_of=_names(d.get("keep_clear_of", []), f"{where}.keep_clear_of", allow_empty=True),
    )


def _layout(raw: Any, where: str) -> LayoutSpec:
    d = _table(raw, where, ("objects", "widen_x_m", "widen_y_m"))
    return LayoutSpec(
        objects=_names(d["objects"], f"{where}.objects") if "objects" in d else None,
        widen_x_m=_range(d.get("widen_x_m", [0.0, 0.0]), f"{where}.widen_x_m", 0.0, 1.0),
        widen_y_m=_range(d.get("widen_y_m", [0.0, 0.0]), f"{where}.widen_y_m", 0.0, 1.0),
    )


_KINDS = {"light": _light, "surfaces": _surfaces, "camera": _camera, "clutter": _clutter, "layout": _layout}


def randomization_from_dict(raw: Any, where: str = "randomization") -> RandomizationSpec:
    """Parse and validate a spec (the format in the module docstring).

    Raises:
        InvalidRandomization: naming the field (``where.kind.field``) and the bad value.
    """
    d = _table(raw, where, tuple(_KINDS))
    return RandomizationSpec(**{k: _KINDS[k](v, f"{where}.{k}") for k, v in d.items() if v is not None})


def _read_json(path: Path) -> Any:
    if not path.is_file():
        raise InvalidRandomization(f"randomisation file {path} does not exist")
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise InvalidRandomization(f"{path}: not valid JSON (line {exc.lineno}: {exc.msg})") from None


def load_variants(path: str | Path) -> dict[str, RandomizationSpec]:
    """Named specs from ``{"variants": {"name": {...spec...}, ...}}`` (optionally a "description")."""
    path = Path(path)
    d = _table(_read_json(path), str(path), ("variants", "description"), required=("variants",))
    variants = d["variants"]
    if not isinstance(variants, Mapping) or not variants:
        raise _fail(f"{path}: variants", f"expected an object of named specs, got {variants!r}")
    out: dict[str, RandomizationSpec] = {}
    for name, spec in variants.items():
        if not isinstance(name, str) or not _NAME_RE.match(name):
            raise _fail(f"{path}: variants", f"variant name {name!r} must be letters, digits and '_'")
        out[name] = randomization_from_dict(spec, f"{path}: variants.{name}")
    return out


def variant(variants: Mapping[str, RandomizationSpec], name: str) -> RandomizationSpec:
    """Look a variant up by name; the error lists the known ones."""
    if name not in variants:
        raise InvalidRandomization(f"no randomisation variant {name!r} (known: {', '.join(sorted(variants))})")
    return variants[name]


def load_task_randomization(task_path: str | Path) -> RandomizationSpec | None:
    """The ``"randomization"`` entry of a task file, or None when it has none."""
    path = Path(task_path)
    raw = _read_json(path)
    if not isinstance(raw, Mapping) or raw.get("randomization") is None:
        return None
    return randomization_from_dict(raw["randomization"], f"{path}: randomization")


# -- the sample ------------------------------------------------------------------------------


@dataclass(frozen=True)
class ExtraLightSample:
    """One added directional light: colours 0..1, ``dir_world`` unit vector it shines along."""

    diffuse_rgb: RGB
    ambient_rgb: RGB
    specular_rgb: RGB
    dir_world: RGB


@dataclass(frozen=True)
class LightSample:
    """``dirs_world``: per listed light (spec order) the unit direction it shines along, or None."""

    intensity_scale: float
    tint_rgb: RGB
    dirs_world: tuple[RGB, ...] | None
    extra: tuple[ExtraLightSample, ...]


@dataclass(frozen=True)
class SurfaceSample:
    """``texture``: "original", "plain" or a PNG path; ``rgb_scale``: albedo x tint per channel;
    ``specular``: the material's specular, or None to keep it."""

    group: str
    texture: str
    rgb_scale: RGB
    specular: float | None = None


@dataclass(frozen=True)
class CameraSample:
    """World-frame move: ``translation_m`` (3,) metres, ``rotation_vec_rad`` (3,) axis x angle."""

    translation_m: RGB
    rotation_vec_rad: RGB

    @property
    def distance_m(self) -> float:
        return float(np.linalg.norm(self.translation_m))

    @property
    def angle_deg(self) -> float:
        return math.degrees(float(np.linalg.norm(self.rotation_vec_rad)))


@dataclass(frozen=True)
class ClutterObject:
    """``size``: MuJoCo geom size (half-extents; cylinder radius, half-height; sphere radius), metres;
    ``pos_m``: world centre; ``yaw_rad`` about world z; ``footprint_radius_m``: xy bounding circle."""

    shape: str
    size: RGB
    pos_m: RGB
    yaw_rad: float
    rgb: RGB
    footprint_radius_m: float


@dataclass(frozen=True)
class LayoutSample:
    objects: tuple[str, ...] | None
    widen_x_m: float
    widen_y_m: float


@dataclass(frozen=True)
class AppearanceSample:
    """One episode's drawn randomisation; a kind is None when the spec does not vary it."""

    seed: int
    light: LightSample | None = None
    surfaces: tuple[SurfaceSample, ...] | None = None
    camera: CameraSample | None = None
    clutter: tuple[ClutterObject, ...] | None = None
    layout: LayoutSample | None = None

    def as_dict(self) -> dict[str, Any]:
        """Plain JSON-able values (tuples as lists)."""
        return json.loads(json.dumps(asdict(self)))


def _rng(seed: int, kind: str, *extra: int) -> np.random.Generator:
    return np.random.default_rng([seed, STREAM_TAG, _STREAM[kind], *extra])


def _u(rng: np.random.Generator, r: Range) -> float:
    return float(rng.uniform(r[0], r[1]))


def _u_rgb(rng: np.random.Generator, r: RGBRange) -> RGB:
    return tuple(float(rng.uniform(a, b)) for a, b in zip(*r))  # type: ignore[return-value]


def _shine_dir(rng: np.random.Generator, el: Range, az: Range) -> RGB:
    """Unit vector a light shines along, coming from (elevation, azimuth), area-uniform on the patch."""
    z = rng.uniform(math.sin(math.radians(el[0])), math.sin(math.radians(el[1])))
    a = math.radians(rng.uniform(az[0], az[1]))
    c = math.sqrt(max(0.0, 1.0 - z * z))
    return (float(-c * math.cos(a)), float(-c * math.sin(a)), float(-z))


def _unit_vector(rng: np.random.Generator) -> np.ndarray:
    v = rng.normal(size=3)
    n = float(np.linalg.norm(v))
    return v / n if n > 1e-12 else np.array([1.0, 0.0, 0.0])


def _sample_light(spec: LightSpec, seed: int) -> LightSample:
    rng = _rng(seed, "light")
    scale = _u(rng, spec.intensity_scale)
    tint = _u_rgb(rng, spec.tint_rgb)
    dirs = None
    if spec.elevation_deg is not None and spec.azimuth_deg is not None:
        dirs = tuple(_shine_dir(rng, spec.elevation_deg, spec.azimuth_deg) for _ in spec.lights)
    extra: list[ExtraLightSample] = []
    if spec.extra is not None:
        e = spec.extra
        for _ in range(int(rng.integers(e.count[0], e.count[1] + 1))):
            t = _u_rgb(rng, e.tint_rgb)
            dif, amb, spe = _u(rng, e.diffuse), _u(rng, e.ambient), _u(rng, e.specular)
            extra.append(ExtraLightSample(
                diffuse_rgb=tuple(dif * c for c in t), ambient_rgb=tuple(amb * c for c in t),  # type: ignore[arg-type]
                specular_rgb=tuple(spe * c for c in t),  # type: ignore[arg-type]
                dir_world=_shine_dir(rng, e.elevation_deg, e.azimuth_deg)))
    return LightSample(intensity_scale=scale, tint_rgb=tint, dirs_world=dirs, extra=tuple(extra))


def _sample_surfaces(spec: SurfaceSpec, seed: int) -> tuple[SurfaceSample, ...]:
    out = []
    for g in spec.groups:
        rng = _rng(seed, "surfaces", zlib.crc32(g.name.encode()))
        texture = g.textures[int(rng.integers(len(g.textures)))]
        albedo = _u(rng, g.albedo)
        tint = _u_rgb(rng, g.tint_rgb)
        specular = _u(rng, g.specular) if g.specular is not None else None
        out.append(SurfaceSample(group=g.name, texture=texture, specular=specular,
                                 rgb_scale=tuple(albedo * c for c in tint)))  # type: ignore[arg-type]
    return tuple(out)


def _sample_camera(spec: CameraJitterSpec, seed: int) -> CameraSample:
    rng = _rng(seed, "camera")
    t = _unit_vector(rng) * _u(rng, spec.translation_m)
    r = _unit_vector(rng) * math.radians(_u(rng, spec.rotation_deg))
    return CameraSample(translation_m=tuple(float(x) for x in t),  # type: ignore[arg-type]
                        rotation_vec_rad=tuple(float(x) for x in r))  # type: ignore[arg-type]


def _sample_clutter(spec: ClutterSpec, seed: int, keep_clear_xy: list[np.ndarray]) -> tuple[ClutterObject, ...]:
    rng = _rng(seed, "clutter")
    placed: list[ClutterObject] = []
    (x0, y0), (x1, y1) = spec.region_xy_m
    for _ in range(int(rng.integers(spec.count[0], spec.count[1] + 1))):
        shape = spec.shapes[int(rng.integers(len(spec.shapes)))]
        a, b, c = (_u(rng, spec.size_m) for _ in range(3))
        if shape == "box":
            size, half_h, r_xy = (a / 2, b / 2, c / 2), c / 2, math.hypot(a, b) / 2
        elif shape == "cylinder":
            size, half_h, r_xy = (a / 2, b / 2, 0.0), b / 2, a / 2
        else:
            size, half_h, r_xy = (a / 2, 0.0, 0.0), a / 2, a / 2
        yaw = float(rng.uniform(0.0, 2.0 * math.pi))
        rgb = _u_rgb(rng, spec.rgb)
        if x1 - x0 < 2 * r_xy or y1 - y0 < 2 * r_xy:
            continue  # the footprint does not fit the region
        xy = rng.uniform([x0 + r_xy, y0 + r_xy], [x1 - r_xy, y1 - r_xy], size=(CLUTTER_TRIES, 2))
        for x, y in xy:
            if all(math.hypot(x - p[0], y - p[1]) - r_xy >= spec.clearance_m for p in keep_clear_xy) and all(
                    math.hypot(x - o.pos_m[0], y - o.pos_m[1]) >= r_xy + o.footprint_radius_m for o in placed):
                placed.append(ClutterObject(shape=shape, size=size,  # type: ignore[arg-type]
                                            pos_m=(float(x), float(y), spec.surface_z_m + half_h),
                                            yaw_rad=yaw, rgb=rgb, footprint_radius_m=r_xy))
                break
    return tuple(placed)


def sample_layout(randomization: RandomizationSpec, seed: int) -> LayoutSample | None:
    """The layout part of :func:`sample` (needed before the reset, which it changes)."""
    spec = randomization.layout
    if spec is None:
        return None
    rng = _rng(_check_seed(seed), "layout")
    return LayoutSample(objects=spec.objects, widen_x_m=_u(rng, spec.widen_x_m), widen_y_m=_u(rng, spec.widen_y_m))


def _check_seed(seed: int) -> int:
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise InvalidRandomization(f"episode seed must be a non-negative integer, got {seed!r}")
    return int(seed)


def sample(randomization: RandomizationSpec, seed: int,
           body_xy_m: Mapping[str, Sequence[float]] | None = None) -> AppearanceSample:
    """Draw one episode's values; a pure function of its arguments.

    Args:
        seed: the episode seed (non-negative integer).
        body_xy_m: world xy (metres) of every body the clutter keeps clear of (after the
            reset); only needed when the spec has clutter.
    """
    seed = _check_seed(seed)
    r = randomization
    clutter = None
    if r.clutter is not None:
        missing = [n for n in r.clutter.keep_clear_of if body_xy_m is None or n not in body_xy_m]
        if missing:
            raise InvalidRandomization(f"clutter keeps clear of {missing}, whose xy positions were not given")
        assert body_xy_m is not None or not r.clutter.keep_clear_of
        keep = [np.asarray(body_xy_m[n], dtype=float)[:2] for n in r.clutter.keep_clear_of]  # type: ignore[index]
        clutter = _sample_clutter(r.clutter, seed, keep)
    return AppearanceSample(
        seed=seed,
        light=_sample_light(r.light, seed) if r.light is not None else None,
        surfaces=_sample_surfaces(r.surfaces, seed) if r.surfaces is not None else None,
        camera=_sample_camera(r.camera, seed) if r.camera is not None else None,
        clutter=clutter,
        layout=sample_layout(r, seed),
    )


def widened_task(task: Task, layout: LayoutSample | None) -> Task:
    """The task with its placement ranges widened on each side as drawn (unchanged for None)."""
    if layout is None:
        return task
    names = {o.name for o in task.objects}
    chosen = set(layout.objects) if layout.objects is not None else names
    unknown = sorted(chosen - names)
    if unknown:
        raise InvalidRandomization(f"layout names object {unknown[0]!r}, which the task lacks (objects: {sorted(names)})")
    wx, wy = layout.widen_x_m, layout.widen_y_m
    objects = tuple(
        replace(o, placement=replace(o.placement,
                                     x_range_m=(o.placement.x_range_m[0] - wx, o.placement.x_range_m[1] + wx),
                                     y_range_m=(o.placement.y_range_m[0] - wy, o.placement.y_range_m[1] + wy)))
        if o.name in chosen else o
        for o in task.objects)
    return replace(task, objects=objects)


# -- preparing the spec ----------------------------------------------------------------------


@dataclass(frozen=True)
class RandomizationHandles:
    """Names of what :func:`prepare_spec` found and added; resolved to ids in :func:`apply`.

    Attributes:
        lights: the listed scene lights (names or model ids).
        spare_lights: added inactive lights, one per possible extra light.
        surface_geoms: group name -> geom names its patterns matched.
        surface_materials: group name -> {choice: added material}, the choice being "plain", a
            PNG path, or "original:<scene material>" for the group's copy of that material.
        camera: the camera that may move, or None.
        clutter_bodies: per slot, shape -> parked body name (each holds one geom).
    """

    lights: tuple[str | int, ...] = ()
    headlight: bool = False
    spare_lights: tuple[str, ...] = ()
    surface_geoms: Mapping[str, tuple[str, ...]] = field(default_factory=dict)
    surface_materials: Mapping[str, Mapping[str, str]] = field(default_factory=dict)
    camera: str | None = None
    clutter_bodies: tuple[Mapping[str, str], ...] = ()
    # model -> the values apply() overwrites, as they were the first time it saw that model
    _defaults: dict[int, tuple[mujoco.MjModel, _Defaults]] = field(default_factory=dict, compare=False, repr=False)

    def __getstate__(self) -> dict[str, Any]:  # the snapshot is per model and process: never pickled
        return {k: v for k, v in self.__dict__.items() if k != "_defaults"}

    def __setstate__(self, state: dict[str, Any]) -> None:
        for k, v in {**state, "_defaults": {}}.items():
            object.__setattr__(self, k, v)


def _safe(name: str) -> str:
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
        light_names = [lt.name for lt in spec.lights]
        for entry in r.light.lights:
            if isinstance(entry, int) and entry >= len(light_names):
                raise InvalidRandomization(f"randomization.light.lights: no light id {entry} "
                                           f"(the scene has {len(light_names)})")
            if isinstance(entry, str) and entry not in light_names:
                raise InvalidRandomization(f"randomization.light.lights: no light named {entry!r} "
                                           f"(lights: {[n or '<unnamed>' for n in light_names]}; an id works too)")
        n_extra = r.light.extra.count[1] if r.light.extra is not None else 0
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
        kw.update(lights=r.light.lights, headlight=r.light.headlight, spare_lights=tuple(spare))
    if r.surfaces is not None:
        geom_names = [g.name for g in spec.geoms if g.name]
        tex_dir = Path(spec.modelfiledir or ".") / spec.texturedir  # MuJoCo's rule; an absolute texturedir wins
        textures: dict[str, str] = {}
        surface_geoms: dict[str, tuple[str, ...]] = {}
        materials: dict[str, dict[str, str]] = {}
        n_mat = 0

        def add_material(group: str, label: str, **attrs: Any) -> str:
            nonlocal n_mat
            mat = spec.add_material(name=f"{PREFIX}{group}_{_safe(label)}_{n_mat}", **attrs)
            n_mat += 1
            return mat.name

        for g in r.surfaces.groups:
            matched: list[str] = []
            for pat in g.geoms:
                hits = fnmatch.filter(geom_names, pat)
                if not hits:
                    raise InvalidRandomization(f"randomization.surfaces.{g.name}.geoms: {pat!r} matches "
                                               "no geom of the scene")
                matched += [h for h in hits if h not in matched]
            for other, names in surface_geoms.items():
                both = sorted(set(names) & set(matched))
                if both:
                    raise InvalidRandomization(f"randomization.surfaces.{g.name}.geoms: geom {both[0]!r} is in "
                                               f"group {other!r} too; a geom can be in one group only")
            surface_geoms[g.name] = tuple(matched)
            own: dict[str, str] = {}
            for t in g.textures:
                if t == TEXTURE_ORIGINAL:  # the group's copies of the scene materials its geoms use
                    for orig in dict.fromkeys(spec.geom(n).material for n in matched):
                        if orig:
                            src = spec.material(orig)
                            copy = spec.material(add_material(g.name, orig, rgba=list(src.rgba)))
                            for attr in ("emission", "specular", "shininess", "reflectance", "metallic",
                                         "roughness", "texuniform", "texrepeat"):
                                setattr(copy, attr, getattr(src, attr))
                            for role, tex in enumerate(src.textures):
                                copy.textures[role] = tex
                            own[f"{TEXTURE_ORIGINAL}:{orig}"] = copy.name
                    continue
                if t != TEXTURE_PLAIN and t not in textures:
                    if not (tex_dir / t).is_file():
                        raise InvalidRandomization(f"randomization.surfaces.{g.name}.textures: {t!r} is not a file "
                                                   f"under {tex_dir} (e.g. 'textures/light-wood.png')")
                    textures[t] = f"{PREFIX}tex_{_safe(Path(t).stem)}_{len(textures)}"
                    tex = spec.add_texture(name=textures[t], type=mujoco.mjtTexture.mjTEXTURE_2D, file=t)
                    tex.colorspace = mujoco.mjtColorSpace.mjCOLORSPACE_SRGB
                name = add_material(g.name, Path(t).stem, texuniform=True, texrepeat=list(g.texrepeat),
                                    specular=0.1, shininess=0.1, reflectance=0.0, rgba=[1.0, 1.0, 1.0, 1.0])
                if t != TEXTURE_PLAIN:
                    spec.material(name).textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = textures[t]
                own[t] = name
            materials[g.name] = own
        kw.update(surface_geoms=surface_geoms, surface_materials=materials)
    if r.camera is not None:
        if r.camera.name not in [c.name for c in spec.cameras]:
            raise InvalidRandomization(f"randomization.camera.name: the scene has no camera {r.camera.name!r}")
        kw.update(camera=r.camera.name)
    if r.clutter is not None:
        body_names = {b.name for b in spec.bodies}
        for n in r.clutter.keep_clear_of:
            if n not in body_names:
                raise InvalidRandomization(f"randomization.clutter.keep_clear_of: the scene has no body {n!r}")
        slots = []
        geom_type = {"box": mujoco.mjtGeom.mjGEOM_BOX, "cylinder": mujoco.mjtGeom.mjGEOM_CYLINDER,
                     "sphere": mujoco.mjtGeom.mjGEOM_SPHERE}
        for i in range(r.clutter.count[1]):
            slot = {}
            for shape in r.clutter.shapes:
                name = f"{PREFIX}clutter{i}_{shape}"
                body = spec.worldbody.add_body(name=name, pos=list(PARKED_POS_M))
                body.add_geom(name=f"{name}_geom", type=geom_type[shape], size=[0.02, 0.02, 0.02], contype=0,
                              conaffinity=0, group=1, density=0.0, rgba=[0.5, 0.5, 0.5, 1.0])
                slot[shape] = name
            slots.append(slot)
        kw.update(clutter_bodies=tuple(slots))
    return RandomizationHandles(**kw)


# -- applying a sample ---------------------------------------------------------------------------


@dataclass
class _Defaults:
    """Ids and the pristine values of everything apply() writes (copied arrays)."""

    light_ids: np.ndarray
    spare_ids: np.ndarray
    light: dict[str, np.ndarray]
    headlight: dict[str, np.ndarray | int]
    geom_ids: dict[str, np.ndarray]
    material_ids: dict[str, dict[str, int]]
    mat: dict[str, np.ndarray]
    geom_rgba: dict[str, np.ndarray]
    geom_matid: dict[str, np.ndarray]
    cam_id: int
    cam: dict[str, Any]
    clutter_body_ids: list[dict[str, int]]
    clutter_geom_ids: list[dict[str, int]]
    body: dict[str, np.ndarray]
    geom: dict[str, np.ndarray]


_LIGHT_FIELDS = ("light_diffuse", "light_ambient", "light_specular", "light_dir", "light_pos", "light_active")
_CLUTTER_GEOM_FIELDS = ("geom_size", "geom_rgba", "geom_rbound", "geom_aabb")


def _id(model: mujoco.MjModel, obj: mujoco.mjtObj, name: str, kind: str) -> int:
    i = mujoco.mj_name2id(model, obj, name)
    if i < 0:
        raise InvalidRandomization(f"the model has no {kind} {name!r}: compile it from the spec prepare_spec edited")
    return i


def _defaults(model: mujoco.MjModel, h: RandomizationHandles) -> _Defaults:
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
    d = _Defaults(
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


def _write_defaults(model: mujoco.MjModel, d: _Defaults) -> None:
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
    _write_defaults(model, _defaults(model, handles))
    mujoco.mj_forward(model, data)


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
    d = _defaults(model, handles)
    _write_defaults(model, d)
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


def _apply_light(model: mujoco.MjModel, data: mujoco.MjData, h: RandomizationHandles, d: _Defaults,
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


def _apply_surfaces(model: mujoco.MjModel, d: _Defaults, samples: tuple[SurfaceSample, ...]) -> None:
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


def _apply_clutter(model: mujoco.MjModel, d: _Defaults, objects: tuple[ClutterObject, ...]) -> None:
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


def _apply_camera(model: mujoco.MjModel, data: mujoco.MjData, d: _Defaults, s: CameraSample) -> None:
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


# -- one call per episode ----------------------------------------------------------------------


def reset_randomized(scene: ResettableScene, data: mujoco.MjData, handles: RandomizationHandles,
                     randomization: RandomizationSpec, seed: int) -> tuple[AppearanceSample, Any]:
    """Reset an episode with its randomisation: widened placement, reset, draw, apply; (what was drawn, the placement).

    ``scene.model`` must be compiled from a spec :func:`prepare_spec` edited with
    ``randomization``. Clutter keeps clear of the bodies' positions after the reset.
    """
    ep_scene = replace(scene, task=widened_task(scene.task, sample_layout(randomization, seed)))
    placement = ep_scene.reset(data, seed)
    xy = None
    if randomization.clutter is not None:
        xy = {n: data.xpos[scene.body_id(n)][:2].copy() for n in randomization.clutter.keep_clear_of}
    drawn = sample(randomization, seed, xy)
    apply(scene.model, data, handles, drawn)
    return drawn, placement
