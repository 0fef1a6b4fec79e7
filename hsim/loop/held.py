"""What the robot holds, as its camera sees it: the look right after a pick.

The grasp check (:func:`controllers.check_grasp`) knows only that *something*
is between the fingers. Two frames say what: the one the pick was decided on
(where each object was) and the first one after the lift (where each object is
now). Each object is seen through its surface keypoints, back-projected. The
robot holds another object than the one it meant (``meant``) when either

- ``meant`` is seen, unambiguously, down on the table well below the hand
  (it never left), or
- another object was seen where the fingers closed, and that spot is empty
  now (it left its place with the hand).

The loop then puts the held thing back where it picked it and looks again.

Only unambiguous sightings count. A learned policy may have nothing to say of a
held object's keypoints: SEA Net, trained on frames where a held nut's keypoints
are hidden, aims a held nut's channels at the nut left on the table. A sighting
another object's keypoints also claim is no evidence that the object is there.

Pure geometry: the verdict is made from the two decisions' 3D keypoints, the
hand's position when it closed and now (forward kinematics), nothing else.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hsim.task import Task
from hsim.targets import Targets3D

#: An object keypoint this close to the grip site is in the hand, m.
IN_HAND_M = 0.07
#: Two objects' keypoints this close (horizontally) claim the same spot, m.
SAME_SPOT_M = 0.03
#: An object seen this close (horizontally) to where the fingers closed was the one grasped, m.
AT_GRASP_M = 0.03
#: The meant object seen this far below the grip site is not in the hand, m. A pick lifts the hand 17 cm
#: over its grasp, so an object left on the table is further down; a held one's surface keypoints come out
#: at the hand or above it (where the hand hides them, the depth finds the hand).
BELOW_HAND_M = 0.10


@dataclass(frozen=True)
class HeldVerdict:
    """The camera's word on what the hand holds after a pick.

    Attributes:
        meant: the object the robot meant to pick (its own record).
        in_hand: the object the frames say is held (None: no evidence either way; ``meant`` when they agree).
        meant_below_m: how far the highest seen keypoint of ``meant`` is below the grip site, m (None: unseen
            or ambiguous).
        left_its_place: another object seen where the fingers closed whose spot is empty now (None: none).
    """

    meant: str
    in_hand: str | None
    meant_below_m: float | None
    left_its_place: str | None

    @property
    def wrong(self) -> bool:
        """Something else than ``meant`` is held (or nothing)."""
        return self.left_its_place is not None or (self.meant_below_m is not None
                                                     and self.meant_below_m > BELOW_HAND_M)


def object_keypoint_names(task: Task, obj: str) -> tuple[str, ...]:
    """The names of ``obj``'s surface keypoints: those on its own body that the camera finds on its surface.

    A keypoint with a ``plane_z_m`` is put on the plane the object rests on (a hole's centre, where the depth
    sees through), which a held object has left: it would say nothing true of where a held object is."""
    body = task.object(obj).body
    return tuple(k.name for k in task.keypoints if k.body == body and k.plane_z_m is None)


def valid_points(points: Targets3D) -> np.ndarray:
    """(N, 3) the valid points, world m."""
    return points.pos_world_m[points.valid]


def min_xy_distance_m(a: np.ndarray, b: np.ndarray) -> float:
    """The least horizontal distance between a point of ``a`` (N, 3) and one of ``b`` (M, 3), m (inf if empty)."""
    if len(a) == 0 or len(b) == 0:
        return float("inf")
    return float(np.min(np.linalg.norm(a[:, None, :2] - b[None, :, :2], axis=2)))


def claimed_by_another(points_of: dict[str, Targets3D], name: str) -> bool:
    """Whether another object's keypoints claim the spot where ``name`` is seen."""
    mine = valid_points(points_of[name])
    return any(min_xy_distance_m(mine, valid_points(p)) < SAME_SPOT_M for n, p in points_of.items() if n != name)


def left_with_the_hand(before_of: dict[str, Targets3D], after_of: dict[str, Targets3D], meant: str,
                       grasp_world_m: np.ndarray) -> str | None:
    """Another object seen (before the pick) where the fingers closed, whose spot no keypoint claims after the
    lift: it left its place with the hand. None when there is none."""
    grasp = np.asarray(grasp_world_m, dtype=float)[None]
    after = [valid_points(p) for p in after_of.values()]
    for name, points in before_of.items():
        spot = valid_points(points)
        if name == meant or len(spot) == 0 or min_xy_distance_m(spot, grasp) >= AT_GRASP_M:
            continue
        if all(min_xy_distance_m(spot, now) >= SAME_SPOT_M for now in after):
            return name
    return None


def held_verdict(task: Task, meant: str, before_of: dict[str, Targets3D], after_of: dict[str, Targets3D],
                 grasp_world_m: np.ndarray, grip_world_m: np.ndarray) -> HeldVerdict:
    """What the frames before the pick and after the lift say the hand holds.

    Args:
        task: the task (its objects and their keypoints).
        meant: the object the robot's record says it holds.
        before_of / after_of: object -> its surface keypoints back-projected from the frame the pick was decided
            on / the first frame after the lift.
        grasp_world_m: (3,) the grip site when the fingers closed, world m.
        grip_world_m: (3,) the grip site now, world m (forward kinematics of the encoders).
    """
    del task  # the objects are the keys of the sightings
    mine = valid_points(after_of[meant]) if meant in after_of else np.zeros((0, 3))
    below = None
    if len(mine) and not claimed_by_another(after_of, meant):
        below = float(grip_world_m[2] - np.max(mine[:, 2]))
    left = left_with_the_hand(before_of, after_of, meant, grasp_world_m)
    in_hand = left if left is not None else (meant if below is not None and below <= BELOW_HAND_M else None)
    return HeldVerdict(meant=meant, in_hand=in_hand, meant_below_m=below, left_its_place=left)
