"""What the robot holds, as its camera sees it: the look right after a pick.

The grasp check (:func:`controllers.check_grasp`) knows only that *something*
is between the fingers. Two frames say what: the one the pick was decided on
(where each object was) and the first one after the lift (where each object is
now), each object seen through its surface keypoints, back-projected. The
robot holds another object than the one it meant when another object was seen
where the fingers closed and no keypoint is seen at that spot now: that object
left its place with the hand. The loop then puts the held thing back where it
picked it and looks again.

The verdict reads where objects were and where the table is now empty, never
where a held object's own keypoints are said to be: a learned policy may have
nothing true to say of those. SEA Net, trained on frames where a held object's
keypoints are hidden, aims a held nut's channels at the nut left on the table
and a held can's at a far corner of the bins (seen on nut assembly seeds
10000-10003 and the can's 10000), so "the meant object is seen on the table"
would be no evidence of anything.

Pure geometry: the verdict is made from the two decisions' 3D keypoints and
where the hand closed (forward kinematics), nothing else.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hsim.world.task import Task
from hsim.world.targets import Targets3D

#: An object seen this close (horizontally) to where the fingers closed was the one grasped, m.
AT_GRASP_M = 0.025
#: A keypoint this close (in 3D: one in the hand above the spot does not count) to that spot after the lift
#: says something is still there, m.
SAME_SPOT_M = 0.035


@dataclass(frozen=True)
class HeldVerdict:
    """The camera's word on what the hand holds after a pick.

    Attributes:
        meant: the object the robot meant to pick (its own record).
        left_its_place: another object seen where the fingers closed whose spot is empty now (None: none).
    """

    meant: str
    left_its_place: str | None

    @property
    def wrong(self) -> bool:
        """Something else than ``meant`` is held."""
        return self.left_its_place is not None

    @property
    def in_hand(self) -> str | None:
        """What the frames say is held instead of ``meant`` (None: no evidence against ``meant``)."""
        return self.left_its_place


def object_keypoint_names(task: Task, obj: str) -> tuple[str, ...]:
    """The names of ``obj``'s surface keypoints: those on its own body that the camera finds on its surface.

    A keypoint with a ``plane_z_m`` is put on the plane the object rests on (a hole's centre, where the depth
    sees through): it says nothing true of where the object is once it is lifted."""
    body = task.object(obj).body
    return tuple(k.name for k in task.keypoints if k.body == body and k.plane_z_m is None)


def valid_points(points: Targets3D) -> np.ndarray:
    """(N, 3) the valid points, world m."""
    return points.pos_world_m[points.valid]


def min_distance_m(a: np.ndarray, b: np.ndarray) -> float:
    """The least distance between a row of ``a`` (N, D) and one of ``b`` (M, D), m (inf if either is empty)."""
    if len(a) == 0 or len(b) == 0:
        return float("inf")
    return float(np.min(np.linalg.norm(a[:, None] - b[None], axis=2)))


def left_with_the_hand(before_of: dict[str, Targets3D], after_of: dict[str, Targets3D], meant: str,
                       grasp_world_m: np.ndarray, placed: tuple[str, ...] = ()) -> str | None:
    """Another object than ``meant`` seen (before the pick) where the fingers closed, with no keypoint seen at
    its spot after the lift: it left its place with the hand. None when there is none.

    An object the robot's record says it placed is no candidate: a policy's channel of a placed object may
    point anywhere (SEA Net's at the nut still to pick), and the robot knows where it put it."""
    grasp_xy = np.asarray(grasp_world_m, dtype=float)[None, :2]
    after = [valid_points(p) for p in after_of.values()]
    for name, points in before_of.items():
        spot = valid_points(points)
        if name == meant or name in placed or len(spot) == 0 or min_distance_m(spot[:, :2], grasp_xy) >= AT_GRASP_M:
            continue
        if all(min_distance_m(spot, now) >= SAME_SPOT_M for now in after):
            return name
    return None


def held_verdict(meant: str, before_of: dict[str, Targets3D], after_of: dict[str, Targets3D],
                 grasp_world_m: np.ndarray, placed: tuple[str, ...] = ()) -> HeldVerdict:
    """What the frames before the pick and after the lift say the hand holds.

    Args:
        meant: the object the robot's record says it holds.
        before_of / after_of: object -> its surface keypoints back-projected from the frame the pick was decided
            on / the first frame after the lift.
        grasp_world_m: (3,) the grip site when the fingers closed, world m (forward kinematics).
        placed: the objects the robot's record says it placed (see :func:`left_with_the_hand`).
    """
    return HeldVerdict(meant=meant, left_its_place=left_with_the_hand(before_of, after_of, meant, grasp_world_m,
                                                                      placed))
