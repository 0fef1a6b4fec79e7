"""Scene randomisation as data: light, surfaces, camera, clutter and layout, drawn per episode.

A :class:`RandomizationSpec` holds *ranges* (:mod:`~hsim.world.randomize.spec`, read by
:func:`randomization_from_dict` or from a file, :mod:`~hsim.world.randomize.variants`);
:func:`sample` draws one episode's values from them, reproducibly from the episode
seed (:mod:`~hsim.world.randomize.draw`); :func:`apply` writes the drawn values into a
compiled model (:mod:`~hsim.world.randomize.appearance`) that :func:`prepare_spec` prepared
(:mod:`~hsim.world.randomize.prepare`). Only lights, colours, materials, the camera and
visual-only clutter change, never the dynamics; ``layout`` widens the task's
placement ranges (:func:`widened_task`). The spec's format, the random streams and
how clutter is placed: `docs/randomization.md`.

Life cycle (one model serves many episodes; :func:`apply` restores the defaults it
snapshotted before it writes, so episodes never leak into each other)::

    spec = hsim.scene.load_spec(path)
    handles = prepare_spec(spec, randomization)   # before compiling
    model = spec.compile()
    data = mujoco.MjData(model)
    drawn, placement = reset_randomized(Scene(path, model, task), data, handles, randomization, seed)
    ...
    restore(model, data, handles)
"""

from hsim.errors import InvalidTask as InvalidTask
from hsim.world.randomize.appearance import apply
from hsim.world.randomize.defaults import ModelDefaults, model_defaults, restore
from hsim.world.randomize.draw import (
    CLUTTER_TRIES,
    STREAM_TAG,
    AppearanceSample,
    CameraSample,
    ClutterObject,
    ExtraLightSample,
    LayoutSample,
    LightSample,
    SurfaceSample,
    sample,
    sample_layout,
)
from hsim.world.randomize.episode import ResettableScene, reset_randomized, widened_task
from hsim.world.randomize.parse import randomization_from_dict
from hsim.world.randomize.handles import RandomizationHandles
from hsim.world.randomize.prepare import MAX_GL_LIGHTS, PARKED_POS_M, PREFIX, prepare_spec
from hsim.world.randomize.spec import (
    CLUTTER_SHAPES,
    MAX_CLUTTER,
    MAX_EXTRA_LIGHTS,
    RGB,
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
    RGBRange,
    SurfaceGroupSpec,
    SurfaceSpec,
)
from hsim.world.randomize.variants import load_task_randomization, load_variants, variant

_defaults = model_defaults  # the snapshot's former name (tests read it)

__all__ = [
    "CLUTTER_SHAPES", "CLUTTER_TRIES", "MAX_CLUTTER", "MAX_EXTRA_LIGHTS", "MAX_GL_LIGHTS", "PARKED_POS_M", "PREFIX",
    "RGB", "STREAM_TAG", "TEXTURE_ORIGINAL", "TEXTURE_PLAIN",
    "AppearanceSample", "CameraJitterSpec", "CameraSample", "ClutterObject", "ClutterSpec", "ExtraLightSample",
    "ExtraLightSpec", "InvalidRandomization", "LayoutSample", "LayoutSpec", "LightSample", "LightSpec",
    "ModelDefaults", "RandomizationHandles", "RandomizationSpec", "Range", "ResettableScene", "RGBRange",
    "SurfaceGroupSpec", "SurfaceSample", "SurfaceSpec",
    "apply", "load_task_randomization", "load_variants", "model_defaults", "prepare_spec", "randomization_from_dict",
    "reset_randomized", "restore", "sample", "sample_layout", "variant", "widened_task",
]
