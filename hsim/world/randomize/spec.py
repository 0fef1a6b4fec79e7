"""The randomisation spec as data: the ranges each kind (light, surfaces, camera, clutter, layout) draws from.

:func:`hsim.world.randomize.randomization_from_dict` builds a :class:`RandomizationSpec`
from its JSON form and validates it; the format, key by key, is in
`docs/randomization.md`. Every range is a ``(min, max)`` tuple.
"""

from __future__ import annotations

from dataclasses import dataclass

from hsim.errors import InvalidTask

Range = tuple[float, float]
RGB = tuple[float, float, float]
RGBRange = tuple[RGB, RGB]

CLUTTER_SHAPES = ("box", "cylinder", "sphere")
TEXTURE_ORIGINAL = "original"
TEXTURE_PLAIN = "plain"
MAX_EXTRA_LIGHTS = 4
MAX_CLUTTER = 16


class InvalidRandomization(InvalidTask):
    """A randomisation spec or variants file is malformed, or names something the scene lacks."""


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
