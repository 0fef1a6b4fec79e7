"""The perception interface: one frame in, one decision out.

Three implementations stand behind it and the loop cannot tell them apart:
SEA Net (learned, :mod:`perception.policies.sea_net_policy`), the oracle
(:mod:`hsim.policies.oracle`, ground-truth keypoints projected through the same
camera model) and the Transporter baseline (:mod:`perception.policies.transporter_policy`,
learned, no class head); ``hsim.policies`` finds them by name. All answer in
pixels; the loop back-projects.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Protocol

import numpy as np

from perception.geometry.camera import CameraModel

if TYPE_CHECKING:
    from perception.geometry.fixture_fit import FixtureTop
    from perception.geometry.rigid_keypoints import ApartPair, RigidPair


@dataclass(frozen=True)
class KeypointGeometry:
    """What a learned policy knows of the task's keypoints besides their pixels.

    Attributes:
        plane_z_m: (K,) world z of the plane a keypoint lies on where it has no surface of its own (a hole's
            centre; NaN elsewhere): a heightmap view places such keypoints on it. Its length is K.
        rigid_pairs: keypoints on one rigid body and their distance (read out together).
        apart_pairs: keypoints on two fixtures and their least distance (read out together too).
        fixture_tops: fixtures' top faces and their keypoints (fitted to the depth image,
            :mod:`perception.geometry.fixture_fit`).
    """

    plane_z_m: np.ndarray
    rigid_pairs: tuple[RigidPair, ...] = ()
    apart_pairs: tuple[ApartPair, ...] = ()
    fixture_tops: tuple[FixtureTop, ...] = ()

    @classmethod
    def unknown(cls, num_keypoints: int) -> KeypointGeometry:
        """K keypoints of which nothing is known (no plane, no pairs)."""
        return cls(np.full(num_keypoints, np.nan))

DONE = "done"


@dataclass(frozen=True)
class Observation:
    """What perception may look at.

    Attributes:
        rgb: (H, W, 3) uint8 frame of the perception camera, or None where nothing reads colour
            (the policy says it does not, ``needs_rgb``, and no log or camera fault asks for it):
            software GL spends most of a frame's rendering on the RGB image.
        depth_m: (H, W) float32 depth, metres.
        time_s: simulation time of the frame.
        segmentation_body: (H, W) int32 body ids, or None. Only the oracle uses
            it (for visibility); SEA Net sees pixels only.
        held_object: what the robot knows of itself: the object its last
            successful grasp holds (None: nothing), from its own grasp check.
        placed_objects: objects the robot has placed, from its own record of
            place primitives that ended well. Neither is the simulator's object
            state; only the headless Transporter baseline reads them, to follow
            the task's order (:mod:`perception.policies.transporter_policy`).
        camera: the calibrated camera model of the frame (a heightmap view reprojects
            the depth through it), or None.
        gripper_opening: the robot's own finger opening, a fraction of fully open (its joint
            encoders), or None; SEA Net's class head reads it where it was trained to.
    """

    rgb: np.ndarray | None
    depth_m: np.ndarray
    time_s: float
    segmentation_body: np.ndarray | None = None
    held_object: str | None = None
    placed_objects: tuple[str, ...] = ()
    camera: CameraModel | None = None
    gripper_opening: float | None = None


@dataclass(frozen=True)
class Decision:
    """Which sub-task is next, and where, as pixels.

    Attributes:
        subtask: index into the task's sub-tasks, or None when the task is done.
        subtask_name: the sub-task's name, or ``"done"``.
        keypoints_uv: (K, 2) float pixel (u, v) of every task keypoint, NaN
            where the policy has no estimate (e.g. not visible).
        keypoint_confidence: (K,) in [0, 1].
        confidence: confidence in the decision as a whole, [0, 1].
        class_probs: (S + 1,) probabilities over sub-tasks and done, or None.
        heatmap: (H, W) float heatmap of the chosen channel for overlays, or None.
        keypoints_world_m: (K, 3) world points of the keypoints where the policy's own view is
            already calibrated 3D (a heightmap: the cell's x, y and its surface height, or a hole
            keypoint's plane); the loop then takes them instead of back-projecting the camera pixels
            (``keypoints_uv`` are their projections). None: the loop back-projects.
    """

    subtask: int | None
    subtask_name: str
    keypoints_uv: np.ndarray
    keypoint_confidence: np.ndarray
    confidence: float
    class_probs: np.ndarray | None = None
    heatmap: np.ndarray | None = field(default=None, repr=False)
    keypoints_world_m: np.ndarray | None = None

    @property
    def done(self) -> bool:
        return self.subtask is None


class PerceptionPolicy(Protocol):
    """Anything that turns an observation into a decision.

    Attributes:
        name: the policy's name (as in the registry, ``hsim.policies``).
        needs_segmentation: the observation must carry the segmentation image (only the
            oracle, which checks which keypoints the camera sees).
        needs_rgb: the observation must carry the RGB image (a policy without the attribute
            is given it).
    """

    name: str
    needs_segmentation: bool
    needs_rgb: bool

    def decide(self, observation: Observation) -> Decision: ...
