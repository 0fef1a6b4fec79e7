"""Parsing and validating a randomisation spec from its JSON form (the format: `docs/randomization.md`).

:func:`randomization_from_dict` turns a plain dict (a task file's ``"randomization"``
entry, one variant of a variants file) into a :class:`~hsim.world.randomize.spec.RandomizationSpec`,
or raises :class:`~hsim.world.randomize.spec.InvalidRandomization` naming the field
(``where.kind.field``) and the bad value. Unknown keys are errors.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping, Sequence
from typing import Any

from hsim.world.randomize.spec import (
    CLUTTER_SHAPES,
    MAX_CLUTTER,
    MAX_EXTRA_LIGHTS,
    RGBRange,
    TEXTURE_ORIGINAL,
    TEXTURE_PLAIN,
    CameraJitterSpec,
    ClutterSpec,
    ExtraLightSpec,
    InvalidRandomization,
    LayoutSpec,
    LightSpec,
    RandomizationSpec,
    Range,
    SurfaceGroupSpec,
    SurfaceSpec,
)

NAME_RE = re.compile(r"^[A-Za-z0-9_]+$")  # a surface group's or a variant's name


def invalid(where: str, msg: str) -> InvalidRandomization:
    """The error for a bad value at ``where`` (e.g. ``randomization.light.tint_rgb``)."""
    return InvalidRandomization(f"{where}: {msg}")


def checked_table(raw: Any, where: str, allowed: Sequence[str], required: Sequence[str] = ()) -> dict[str, Any]:
    """``raw`` as a dict, checked to be an object with only ``allowed`` keys and every ``required`` one."""
    if not isinstance(raw, Mapping):
        raise invalid(where, f"expected an object, got {raw!r}")
    unknown = [k for k in raw if k not in allowed]
    if unknown:
        raise invalid(where, f"unknown field {unknown[0]!r} (known: {', '.join(allowed)})")
    for k in required:
        if k not in raw:
            raise invalid(where, f"missing field {k!r}")
    return dict(raw)


def _number(v: Any, where: str) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise invalid(where, f"expected a number, got {v!r}")
    f = float(v)
    if not math.isfinite(f):
        raise invalid(where, f"must be finite, got {v!r}")
    return f


def _range(v: Any, where: str, lo: float, hi: float) -> Range:
    if not isinstance(v, (list, tuple)) or len(v) != 2:
        raise invalid(where, f"expected a range [min, max], got {v!r}")
    a, b = _number(v[0], where), _number(v[1], where)
    if a > b:
        raise invalid(where, f"range {list(v)!r} has min > max")
    if a < lo or b > hi:
        raise invalid(where, f"range {list(v)!r} is outside [{lo:g}, {hi:g}]")
    return a, b


def _int_range(v: Any, where: str, lo: int, hi: int) -> tuple[int, int]:
    if (not isinstance(v, (list, tuple)) or len(v) != 2
            or any(isinstance(x, bool) or not isinstance(x, int) for x in v)):
        raise invalid(where, f"expected an integer range [min, max], got {v!r}")
    a, b = int(v[0]), int(v[1])
    if a > b:
        raise invalid(where, f"range {list(v)!r} has min > max")
    if a < lo or b > hi:
        raise invalid(where, f"range {list(v)!r} is outside [{lo}, {hi}]")
    return a, b


def _rgb_range(v: Any, where: str) -> RGBRange:
    if (not isinstance(v, (list, tuple)) or len(v) != 2
            or any(not isinstance(c, (list, tuple)) or len(c) != 3 for c in v)):
        raise invalid(where, f"expected [[r, g, b] min, [r, g, b] max], got {v!r}")
    lo = tuple(_number(x, where) for x in v[0])
    hi = tuple(_number(x, where) for x in v[1])
    for a, b in zip(lo, hi):
        if a > b:
            raise invalid(where, f"range {v!r} has min > max")
        if a < 0.0 or b > 1.0:
            raise invalid(where, f"range {v!r} is outside [0, 1]")
    return lo, hi  # type: ignore[return-value]


def _names(v: Any, where: str, *, allow_int: bool = False, allow_empty: bool = False) -> tuple[Any, ...]:
    if not isinstance(v, (list, tuple)) or (not v and not allow_empty):
        raise invalid(where, f"expected a {'' if allow_empty else 'non-empty '}list of names, got {v!r}")
    out: list[Any] = []
    for x in v:
        if allow_int and isinstance(x, int) and not isinstance(x, bool):
            if x < 0:
                raise invalid(where, f"light id {x!r} is negative")
        elif not isinstance(x, str) or not x:
            raise invalid(where, f"expected {'a name or an id' if allow_int else 'a name'}, got {x!r}")
        if x in out:
            raise invalid(where, f"{x!r} is listed twice")
        out.append(x)
    return tuple(out)


def _bool(v: Any, where: str) -> bool:
    if not isinstance(v, bool):
        raise invalid(where, f"expected true or false, got {v!r}")
    return v


_WHITE: RGBRange = ((1.0, 1.0, 1.0), (1.0, 1.0, 1.0))


def _angles(d: dict[str, Any], where: str) -> tuple[Range | None, Range | None]:
    if ("elevation_deg" in d) != ("azimuth_deg" in d):
        raise invalid(where, "give both elevation_deg and azimuth_deg, or neither")
    if "elevation_deg" not in d:
        return None, None
    el = _range(d["elevation_deg"], f"{where}.elevation_deg", 0.0, 90.0)
    az = _range(d["azimuth_deg"], f"{where}.azimuth_deg", -360.0, 720.0)
    if az[1] - az[0] > 360.0:
        raise invalid(f"{where}.azimuth_deg", f"range {list(d['azimuth_deg'])!r} spans more than 360 degrees")
    return el, az


def _light(raw: Any, where: str) -> LightSpec:
    d = checked_table(raw, where, ("lights", "headlight", "intensity_scale", "tint_rgb", "elevation_deg",
                            "azimuth_deg", "extra"), required=("lights",))
    el, az = _angles(d, where)
    extra = None
    if "extra" in d:
        w = f"{where}.extra"
        e = checked_table(d["extra"], w, ("count", "diffuse", "ambient", "specular", "tint_rgb", "elevation_deg",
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
        raise invalid(where, f"expected an object of named surface groups, got {raw!r}")
    groups = []
    for name, g in raw.items():
        w = f"{where}.{name}"
        if not isinstance(name, str) or not NAME_RE.match(name):
            raise invalid(where, f"group name {name!r} must be letters, digits and '_'")
        d = checked_table(g, w, ("geoms", "albedo", "tint_rgb", "textures", "texrepeat", "specular"), required=("geoms",))
        textures = _names(d.get("textures", [TEXTURE_ORIGINAL]), f"{w}.textures")
        for t in textures:
            if t not in (TEXTURE_ORIGINAL, TEXTURE_PLAIN) and not t.lower().endswith(".png"):
                raise invalid(f"{w}.textures", f"{t!r} is neither 'original', 'plain' nor a .png path")
        rep = d.get("texrepeat", [2.0, 2.0])
        if not isinstance(rep, (list, tuple)) or len(rep) != 2:
            raise invalid(f"{w}.texrepeat", f"expected [x, y], got {rep!r}")
        texrepeat = (_number(rep[0], f"{w}.texrepeat"), _number(rep[1], f"{w}.texrepeat"))
        if min(texrepeat) <= 0.0:
            raise invalid(f"{w}.texrepeat", f"must be positive, got {rep!r}")
        groups.append(SurfaceGroupSpec(
            name=name, geoms=_names(d["geoms"], f"{w}.geoms"),
            albedo=_range(d.get("albedo", [1.0, 1.0]), f"{w}.albedo", 0.0, 1.0),
            tint_rgb=_rgb_range(d["tint_rgb"], f"{w}.tint_rgb") if "tint_rgb" in d else _WHITE,
            textures=textures, texrepeat=texrepeat,
            specular=_range(d["specular"], f"{w}.specular", 0.0, 1.0) if "specular" in d else None,
        ))
    return SurfaceSpec(groups=tuple(groups))


def _camera(raw: Any, where: str) -> CameraJitterSpec:
    d = checked_table(raw, where, ("name", "translation_m", "rotation_deg"), required=("name",))
    if not isinstance(d["name"], str) or not d["name"]:
        raise invalid(f"{where}.name", f"expected a camera name, got {d['name']!r}")
    return CameraJitterSpec(
        name=d["name"],
        translation_m=_range(d.get("translation_m", [0.0, 0.0]), f"{where}.translation_m", 0.0, 0.5),
        rotation_deg=_range(d.get("rotation_deg", [0.0, 0.0]), f"{where}.rotation_deg", 0.0, 45.0),
    )


def _clutter(raw: Any, where: str) -> ClutterSpec:
    d = checked_table(raw, where, ("count", "shapes", "size_m", "rgb", "region_xy_m", "surface_z_m", "clearance_m",
                            "keep_clear_of"), required=("count", "size_m", "region_xy_m", "surface_z_m"))
    shapes = _names(d.get("shapes", list(CLUTTER_SHAPES)), f"{where}.shapes")
    for s in shapes:
        if s not in CLUTTER_SHAPES:
            raise invalid(f"{where}.shapes", f"unknown shape {s!r} (known: {', '.join(CLUTTER_SHAPES)})")
    reg = d["region_xy_m"]
    w = f"{where}.region_xy_m"
    if (not isinstance(reg, (list, tuple)) or len(reg) != 2
            or any(not isinstance(c, (list, tuple)) or len(c) != 2 for c in reg)):
        raise invalid(w, f"expected [[x_min, y_min], [x_max, y_max]], got {reg!r}")
    (x0, y0), (x1, y1) = ((_number(a, w), _number(b, w)) for a, b in reg)
    if x0 > x1 or y0 > y1:
        raise invalid(w, f"{reg!r} has min > max")
    clearance = _number(d.get("clearance_m", 0.0), f"{where}.clearance_m")
    if clearance < 0.0:
        raise invalid(f"{where}.clearance_m", f"must be >= 0, got {d['clearance_m']!r}")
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
    d = checked_table(raw, where, ("objects", "widen_x_m", "widen_y_m"))
    return LayoutSpec(
        objects=_names(d["objects"], f"{where}.objects") if "objects" in d else None,
        widen_x_m=_range(d.get("widen_x_m", [0.0, 0.0]), f"{where}.widen_x_m", 0.0, 1.0),
        widen_y_m=_range(d.get("widen_y_m", [0.0, 0.0]), f"{where}.widen_y_m", 0.0, 1.0),
    )


_KINDS = {"light": _light, "surfaces": _surfaces, "camera": _camera, "clutter": _clutter, "layout": _layout}


def randomization_from_dict(raw: Any, where: str = "randomization") -> RandomizationSpec:
    """Parse and validate a spec (the format: `docs/randomization.md`).

    Raises:
        InvalidRandomization: naming the field (``where.kind.field``) and the bad value.
    """
    d = checked_table(raw, where, tuple(_KINDS))
    return RandomizationSpec(**{k: _KINDS[k](v, f"{where}.{k}") for k, v in d.items() if v is not None})
