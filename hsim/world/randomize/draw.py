"""Drawing one episode's values from a spec: :func:`sample`, reproducible from the episode seed.

What is drawn is data (:class:`AppearanceSample` and its parts, world frame, metres,
radians, colours 0..1); :func:`hsim.world.randomize.apply` writes it into a model and
:func:`hsim.world.randomize.widened_task` applies the layout part. Every kind draws from its
own generator ``np.random.default_rng([seed, STREAM_TAG, k])`` (k = 1 light,
2 surfaces with the group name's CRC-32 appended, 3 camera, 4 clutter, 5 layout), so it
never shares a stream with the placement sampler (``default_rng(seed)``) and adding
one kind to a spec does not change what the others draw.
"""

from __future__ import annotations

import json
import math
import zlib
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from hsim.world.randomize.spec import (
    RGB,
    CameraJitterSpec,
    ClutterSpec,
    InvalidRandomization,
    LightSpec,
    RandomizationSpec,
    Range,
    RGBRange,
    SurfaceSpec,
)

STREAM_TAG = 0xA77  # second word of every randomisation seed: never the placement sampler's stream
_STREAM = {"light": 1, "surfaces": 2, "camera": 3, "clutter": 4, "layout": 5}
CLUTTER_TRIES = 200  # random spots tried per clutter object before it is left out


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
