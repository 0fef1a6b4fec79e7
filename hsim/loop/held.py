"""What the robot holds, as its camera sees it: the look right after a pick.

The grasp check (:func:`controllers.check_grasp`) knows only that *something*
is between the fingers. The first decision after the lift says what: each
object's keypoints, back-projected from that frame, lie either at the hand
(held) or down on the table. When the object the robot meant to pick is
seen away from its hand, it holds something else (or its object slipped back
down): the loop puts the held thing back where it picked it and looks again.

Only unambiguous sightings count. A learned policy may have nothing to say of a
held object's keypoints: SEA Net, trained on frames where a held nut's keypoints
are hidden, aims both nuts' channels at the one left on the table. A meant
object seen at a spot another object's keypoints also claim is no evidence.

Pure geometry: the verdict is made from the decision's 3D keypoints and the
hand's position by forward kinematics, nothing else.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hsim.task import Task
from hsim.targets import Targets3D

#: An object keypoint this close to the grip site is in the hand, m.
IN_HAND_M = 0.07
#: Two objects' keypoints this close (horizontally) claim the same spot: the sighting is ambiguous, m.
SAME_SPOT_M = 0.03
#: The meant object seen this far below the grip site is not in the hand, m. A pick lifts the hand 17 cm
#: over its grasp, so an object left on the table is further down; a held one's surface keypoints come out
#: at the hand or above it (where the hand hides them, the depth finds the hand).
BELOW_HAND_M = 0.10


@dataclass(frozen=True)
class HeldVerdict:
    """The camera's word on what the hand holds after a pick.

    Attributes:
        meant: the object the robot meant to pick (its own record).
        in_hand: the object whose keypoints this frame places at the hand (None: none seen there).
        meant_distance_m: the nearest seen keypoint of ``meant`` from the grip site, m (None: unseen).
        meant_below_m: how far the highest seen keypoint of ``meant`` is below the grip site, m (None: unseen).
        ambiguous: another object's keypoints claim the spot where ``meant`` is seen.
    """

    meant: str
    in_hand: str | None
    meant_distance_m: float | None
    meant_below_m: float | None = None
    ambiguous: bool = False

    @property
    def wrong(self) -> bool:
        """The meant object is seen, unambiguously, down on the table below the hand: something else is held
        (or nothing)."""
        return self.meant_below_m is not None and self.meant_below_m > BELOW_HAND_M and not self.ambiguous


def nearest_to_hand_m(points: Targets3D, grip_world_m: np.ndarray) -> float | None:
    """The least distance of the valid points from the grip site, m (None: none valid)."""
    pts = points.pos_world_m[points.valid]
    if len(pts) == 0:
        return None
    return float(np.min(np.linalg.norm(pts - np.asarray(grip_world_m, dtype=float), axis=1)))


def object_keypoint_names(task: Task, obj: str) -> tuple[str, ...]:
    """The names of ``obj``'s surface keypoints: those on its own body that the camera finds on its surface.

    A keypoint with a ``plane_z_m`` is put on the plane the object rests on (a hole's centre, where the depth
    sees through), which a held object has left: it would say nothing true of where a held object is."""
    body = task.object(obj).body
    return tuple(k.name for k in task.keypoints if k.body == body and k.plane_z_m is None)


def held_verdict(task: Task, meant: str, points_of: dict[str, Targets3D], grip_world_m: np.ndarray) -> HeldVerdict:
    """Which object the frame places in the hand, and whether it is the meant one.

    Args:
        task: the task (its objects and their keypoints).
        meant: the object the robot's record says it holds.
        points_of: object -> its keypoints back-projected from the frame after the pick.
        grip_world_m: (3,) the grip site, world m (forward kinematics of the encoders).
    """
    distances = {name: nearest_to_hand_m(points, grip_world_m) for name, points in points_of.items()}
    seen = {name: d for name, d in distances.items() if d is not None and d < IN_HAND_M}
    in_hand = min(seen, key=seen.__getitem__) if seen else None
    mine = points_of.get(meant)
    heights = [] if mine is None else mine.pos_world_m[mine.valid][:, 2]
    below = float(grip_world_m[2] - max(heights)) if len(heights) else None
    return HeldVerdict(meant=meant, in_hand=in_hand, meant_distance_m=distances.get(meant), meant_below_m=below,
                       ambiguous=meant in points_of and any(
                           same_spot(points_of[meant], points, SAME_SPOT_M)
                           for name, points in points_of.items() if name != meant))


def same_spot(a: Targets3D, b: Targets3D, within_m: float) -> bool:
    """Whether a valid point of ``a`` lies within ``within_m`` (horizontally) of a valid point of ``b``."""
    pa, pb = a.pos_world_m[a.valid][:, :2], b.pos_world_m[b.valid][:, :2]
    if len(pa) == 0 or len(pb) == 0:
        return False
    return bool(np.min(np.linalg.norm(pa[:, None] - pb[None], axis=2)) < within_m)
