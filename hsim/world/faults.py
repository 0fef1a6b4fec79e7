"""Faults in the loop: a camera that drops and noises frames, depth with holes, noisy late torques, a push, slippery fingers.

Each fault is a switch (``hsim run --faults NAME ...``) at one fixed level, with
a model a reader can check against a real robot cell:

============  ==========================================================================================
``camera``    every RGB frame gets additive Gaussian noise of sigma 5/255 of full scale (clipped, per
              pixel and channel), and 10% of the frames the loop asks for never arrive. The loop notices
              a missing frame and asks again one camera period (1/30 s) later, the arm holding still.
``depth``     2% of the depth image's pixels read 0 (no return), in square blobs of 1-3 px, as a
              structured-light or time-of-flight sensor leaves them at edges and on shiny parts. Back-
              projection reads the nearest valid depth near a keypoint's pixel
              (:func:`perception.geometry.camera.sample_depth`); the heightmap view leaves a hole's cells to be
              filled from their measured neighbours; with no valid depth nearby the loop looks again.
``actuation`` every arm torque is applied one control step late and with multiplicative Gaussian noise
              of 5% (per joint and step, then clipped to the actuator's range). The joint-space tracking
              is feedback; the settle check waits for the arm to stop.
``push``      one horizontal impulse of 0.5 N s on one nut (drawn per episode), in a direction and at a
              time drawn in [3, 15] s of simulated time, spread over 0.1 s: enough to throw a resting nut
              off the table, so the loop, finding no nut, ends as ``unsure_perception`` rather than act on
              a remembered position.
``nudge``     the same push at 0.03 N s, which slides a resting nut a few centimetres and leaves it in
              reach: the next look finds it again; a grasp that closes on nothing is retried.
``friction``  the finger pads' sliding friction is halved. A nut that slips out of the hand on its way
              to the peg is noticed (the fingers close on nothing before the lowering) and picked again
              from a fresh look.
``offset``    every place's target keypoints (a peg's top and its yaw point, as back-projected) are
              moved 3 mm together in a horizontal direction drawn for each place: perception a few
              millimetres off where a fit is tight, to measure what a place tolerates.
============  ==========================================================================================

Every fault is drawn from its own random stream of the episode seed
(``default_rng([seed, STREAM_TAG, k])``), so a fault changes nothing else an
episode draws, and with every fault off no code path of the loop changes:
per-seed outcomes are identical to a run without this module
(``tests/data/golden_outcomes.json``). What each fault does to the loop, measured: ``docs/faults.md``.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, fields

import mujoco
import numpy as np

from hsim.errors import InvalidConfig
from hsim.world.targets import Targets3D

STREAM_TAG = 0xFA17
"""Tag of the faults' random streams (beside the placement's and the randomisation's)."""

CAMERA_PERIOD_S = 1.0 / 30.0
"""How long the loop waits for the next frame after one did not arrive (a 30 Hz camera)."""

MAX_DROPPED_IN_A_ROW = 20
"""Frames that may fail to arrive in a row before the episode fails as unsure perception."""


@dataclass(frozen=True)
class FaultSpec:
    """Levels of the fault models (zero, or 1.0 for a scale: off).

    Attributes:
        image_noise_sigma: std of additive Gaussian noise on every RGB value, as a fraction of full scale.
        frame_drop_rate: probability that a frame the loop asks for does not arrive.
        depth_hole_fraction: fraction of depth pixels without a return (0 m), in 1-3 px square blobs.
        torque_noise_fraction: std of multiplicative Gaussian noise on every arm torque.
        actuation_delay_steps: control steps between a torque's command and its actuation.
        push_impulse_N_s: horizontal impulse of one push on one nut (N s; 0: no push).
        push_window_s: (earliest, latest) simulated time of the push, s.
        push_duration_s: over how long the push's force acts, s.
        finger_friction_scale: factor on the finger geoms' sliding friction.
        place_offset_m: horizontal error added to every place's targets, m (0: none).
    """

    image_noise_sigma: float = 0.0
    frame_drop_rate: float = 0.0
    depth_hole_fraction: float = 0.0
    torque_noise_fraction: float = 0.0
    actuation_delay_steps: int = 0
    push_impulse_N_s: float = 0.0
    push_window_s: tuple[float, float] = (3.0, 15.0)
    push_duration_s: float = 0.1
    finger_friction_scale: float = 1.0
    place_offset_m: float = 0.0

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            values = value if isinstance(value, tuple) else (value,)
            if any(isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0
                   for v in values):
                raise InvalidConfig(f"fault level {f.name} must be a finite number >= 0, got {value!r}")
        for name in ("frame_drop_rate", "depth_hole_fraction"):
            if getattr(self, name) >= 1.0:
                raise InvalidConfig(f"fault level {name} must be below 1, got {getattr(self, name)!r}")
        if self.push_window_s[0] > self.push_window_s[1]:
            raise InvalidConfig(f"push_window_s must be (earliest, latest), got {self.push_window_s!r}")
        if self.push_duration_s <= 0:
            raise InvalidConfig("push_duration_s must be > 0")
        if self.finger_friction_scale <= 0:
            raise InvalidConfig("finger_friction_scale must be > 0")
        if int(self.actuation_delay_steps) != self.actuation_delay_steps:
            raise InvalidConfig(f"actuation_delay_steps must be a whole number, got {self.actuation_delay_steps!r}")

    @property
    def any(self) -> bool:
        """Whether any fault is on."""
        return self != FaultSpec()

    def combined(self, other: FaultSpec) -> FaultSpec:
        """Both faults at once: each level the one that is on (other's where both are)."""
        off = FaultSpec()
        return FaultSpec(**{f.name: getattr(other, f.name) if getattr(other, f.name) != getattr(off, f.name)
                            else getattr(self, f.name) for f in fields(self)})


FAULTS: dict[str, FaultSpec] = {
    "camera": FaultSpec(image_noise_sigma=5.0 / 255.0, frame_drop_rate=0.10),
    "depth": FaultSpec(depth_hole_fraction=0.02),
    "actuation": FaultSpec(torque_noise_fraction=0.05, actuation_delay_steps=1),
    "push": FaultSpec(push_impulse_N_s=0.5),
    "nudge": FaultSpec(push_impulse_N_s=0.03),
    "friction": FaultSpec(finger_friction_scale=0.5),
    "offset": FaultSpec(place_offset_m=0.003),
}
"""The named faults of ``hsim run --faults`` at the levels of the fault study (docs/results/faults.md)."""


def fault_spec(names: tuple[str, ...] | list[str]) -> FaultSpec:
    """The spec of named faults together (none: every fault off)."""
    spec = FaultSpec()
    for name in names:
        if name not in FAULTS:
            raise InvalidConfig(f"unknown fault {name!r}: choose from {', '.join(FAULTS)}")
        spec = spec.combined(FAULTS[name])
    return spec


# -- pure models ---------------------------------------------------------------------------------
def noisy_rgb(rgb: np.ndarray, sigma: float, rng: np.random.Generator) -> np.ndarray:
    """``rgb`` (H, W, 3) uint8 with additive Gaussian noise of std ``sigma`` x 255, rounded and clipped."""
    noise = rng.normal(0.0, sigma * 255.0, size=rgb.shape)
    return np.clip(np.rint(rgb.astype(np.float64) + noise), 0, 255).astype(np.uint8)


def depth_hole_mask(shape_hw: tuple[int, int], fraction: float, rng: np.random.Generator) -> np.ndarray:
    """(H, W) bool: pixels without a depth return, about ``fraction`` of them, in 1-3 px square blobs."""
    h, w = shape_hw
    mask = np.zeros((h, w), dtype=bool)
    if fraction <= 0:
        return mask
    target = fraction * h * w
    while mask.sum() < target:
        n = max(1, int(math.ceil((target - mask.sum()) / 4.0)))
        sides = rng.integers(1, 4, size=n)
        rows = rng.integers(0, h, size=n)
        cols = rng.integers(0, w, size=n)
        for r, c, s in zip(rows, cols, sides):
            mask[r:r + s, c:c + s] = True
    return mask


class Actuation:
    """The arm's torques as the motors apply them: ``delay_steps`` control steps late, with multiplicative noise.

    Call it with each control step's commanded torques; it returns the torques applied in that step
    (the first ``delay_steps`` steps apply the torque the arm already had).
    """

    def __init__(self, noise_fraction: float, delay_steps: int, rng: np.random.Generator,
                 initial_tau: np.ndarray) -> None:
        self.noise_fraction = float(noise_fraction)
        self.rng = rng
        self._queue = [np.asarray(initial_tau, dtype=float).copy() for _ in range(int(delay_steps))]

    def __call__(self, tau_commanded: np.ndarray) -> np.ndarray:
        self._queue.append(np.asarray(tau_commanded, dtype=float).copy())
        tau = self._queue.pop(0)
        if self.noise_fraction > 0:
            tau = tau * (1.0 + self.rng.normal(0.0, self.noise_fraction, size=tau.shape))
        return tau


@dataclass(frozen=True)
class Push:
    """One push: on body ``body_id`` from ``t_start_s`` for ``duration_s`` with force ``force_world_N`` (3,)."""

    body_id: int
    body: str
    t_start_s: float
    duration_s: float
    force_world_N: np.ndarray


class EpisodeFaults:
    """The faults of one episode, drawn from its seed; the loop calls these at its injection points.

    Args:
        spec: the fault levels.
        seed: the episode seed.
        model: the compiled scene (the finger friction is scaled in it for the episode, see :meth:`applied`).
        finger_geom_ids: the geoms whose friction ``friction`` scales.
        push_bodies: (name, body id) of the bodies a push may hit (the task's objects).
    """

    def __init__(self, spec: FaultSpec, seed: int, model: mujoco.MjModel, finger_geom_ids: list[int],
                 push_bodies: list[tuple[str, int]]) -> None:
        self.spec = spec
        self.model = model
        self.finger_geom_ids = list(finger_geom_ids)
        self._rng = {k: np.random.default_rng([seed, STREAM_TAG, i])
                     for i, k in enumerate(("frames", "noise", "depth", "actuation", "push", "place"), start=1)}
        self.frames_dropped = 0
        self.push: Push | None = None
        if spec.push_impulse_N_s > 0 and push_bodies:
            rng = self._rng["push"]
            name, bid = push_bodies[int(rng.integers(len(push_bodies)))]
            t0 = float(rng.uniform(*spec.push_window_s))
            angle = float(rng.uniform(0.0, 2.0 * math.pi))
            force = spec.push_impulse_N_s / spec.push_duration_s * np.array([math.cos(angle), math.sin(angle), 0.0])
            self.push = Push(bid, name, t0, spec.push_duration_s, force)
        self._pushing = False
        self.pushed = False

    # -- the camera -------------------------------------------------------------------------------
    def frame_arrives(self) -> bool:
        """Whether the frame asked for now arrives (False: dropped)."""
        if self.spec.frame_drop_rate <= 0:
            return True
        arrives = bool(self._rng["frames"].random() >= self.spec.frame_drop_rate)
        self.frames_dropped += int(not arrives)
        return arrives

    def rgb(self, rgb: np.ndarray) -> np.ndarray:
        return rgb if self.spec.image_noise_sigma <= 0 else noisy_rgb(rgb, self.spec.image_noise_sigma, self._rng["noise"])

    def depth_m(self, depth_m: np.ndarray) -> np.ndarray:
        if self.spec.depth_hole_fraction <= 0:
            return depth_m
        out = depth_m.copy()
        out[depth_hole_mask(depth_m.shape, self.spec.depth_hole_fraction, self._rng["depth"])] = 0.0
        return out

    def place_targets(self, targets: Targets3D) -> Targets3D:
        """A place's back-projected targets, all moved by ``place_offset_m`` in one horizontal direction drawn
        for this place (unchanged with the fault off)."""
        r = self.spec.place_offset_m
        if r <= 0:
            return targets
        angle = float(self._rng["place"].uniform(0.0, 2.0 * math.pi))
        offset_world_m = np.array([r * math.cos(angle), r * math.sin(angle), 0.0])
        return Targets3D(targets.names, targets.pos_world_m + offset_world_m, targets.valid)

    # -- the arm ----------------------------------------------------------------------------------
    def actuation(self, initial_tau: np.ndarray) -> Actuation | None:
        """The episode's actuation model (None: torques applied as commanded)."""
        if self.spec.torque_noise_fraction <= 0 and self.spec.actuation_delay_steps == 0:
            return None
        return Actuation(self.spec.torque_noise_fraction, self.spec.actuation_delay_steps, self._rng["actuation"],
                         initial_tau)

    # -- the world --------------------------------------------------------------------------------
    def step(self, data: mujoco.MjData) -> str | None:
        """After a control step: start or end the push; returns 'push' when one starts."""
        p = self.push
        if p is None or self.pushed:
            return None
        t = float(data.time)
        if not self._pushing and t >= p.t_start_s:
            data.xfrc_applied[p.body_id, :3] = p.force_world_N
            self._pushing = True
            return "push"
        if self._pushing and t >= p.t_start_s + p.duration_s:
            data.xfrc_applied[p.body_id, :3] = 0.0
            self._pushing, self.pushed = False, True
        return None

    @contextmanager
    def applied(self) -> Iterator[EpisodeFaults]:
        """The episode's changes to the shared model (finger friction), undone at the end."""
        scale = self.spec.finger_friction_scale
        saved = self.model.geom_friction[self.finger_geom_ids, 0].copy()
        if scale != 1.0:
            self.model.geom_friction[self.finger_geom_ids, 0] = saved * scale
        try:
            yield self
        finally:
            self.model.geom_friction[self.finger_geom_ids, 0] = saved


def finger_geom_ids(model: mujoco.MjModel, finger_bodies: list[str] | tuple[str, ...]) -> list[int]:
    """The colliding geoms of the finger bodies and their children (the pads)."""
    roots = {mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, b) for b in finger_bodies}
    out = []
    for g in range(model.ngeom):
        b = int(model.geom_bodyid[g])
        inside = False
        while b > 0:
            if b in roots:
                inside = True
                break
            b = int(model.body_parentid[b])
        if inside and (model.geom_contype[g] or model.geom_conaffinity[g]):
            out.append(g)
    return out
