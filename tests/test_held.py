"""The look after a pick (hsim.loop.held): which object the two frames say is in the hand, from geometry alone."""

from __future__ import annotations

import numpy as np

from hsim.loop.held import AT_GRASP_M, held_verdict, object_keypoint_names
from hsim.world.targets import Targets3D

TABLE_Z = 0.83
A = np.array([0.0, 0.2, TABLE_Z])   # where the meant object stood
B = np.array([0.0, -0.2, TABLE_Z])  # where the other one stood
IN_HAND = np.array([0.0, 0.2, 1.07])  # a keypoint of a held object, up at the hand


def seen(*points) -> Targets3D:
    pts = np.array([p if p is not None else [np.nan] * 3 for p in points], dtype=float).reshape(-1, 3)
    return Targets3D(tuple(f"k{i}" for i in range(len(pts))), pts, np.all(np.isfinite(pts), axis=1))


def test_the_meant_object_picked_leaves_the_other_in_its_place() -> None:
    before = {"SquareNut": seen(A), "RoundNut": seen(B)}
    after = {"SquareNut": seen(IN_HAND), "RoundNut": seen(B)}
    v = held_verdict("SquareNut", before, after, A + [0.0, 0.008, 0.005])
    assert not v.wrong and v.in_hand is None


def test_another_object_gone_from_where_the_fingers_closed_is_held() -> None:
    """The probe: the pick was aimed at the other nut (both seen there before); after the lift both channels
    point at the meant nut, still on the table; the other nut's spot is empty."""
    before = {"SquareNut": seen(B), "RoundNut": seen(B)}
    after = {"SquareNut": seen(A), "RoundNut": seen(A)}
    v = held_verdict("SquareNut", before, after, B + [0.0, 0.008, 0.0])
    assert v.wrong and v.left_its_place == "RoundNut" and v.in_hand == "RoundNut"


def test_a_spot_still_claimed_after_the_lift_was_not_left() -> None:
    before = {"SquareNut": seen(B), "RoundNut": seen(B)}
    after = {"SquareNut": seen(A), "RoundNut": seen(B + [0.01, 0.0, 0.0])}
    assert not held_verdict("SquareNut", before, after, B).wrong


def test_a_keypoint_in_the_hand_above_the_spot_does_not_claim_it() -> None:
    """The oracle sees the held nut's handle at the hand, 17 cm over the spot it left: the spot is empty."""
    before = {"SquareNut": seen(B), "RoundNut": seen(B)}
    after = {"SquareNut": seen(A), "RoundNut": seen(B + [0.0, 0.0, 0.17])}
    assert held_verdict("SquareNut", before, after, B).left_its_place == "RoundNut"


def test_an_object_away_from_the_grasp_is_not_the_one_grasped() -> None:
    before = {"SquareNut": seen(A), "RoundNut": seen(A + [2 * AT_GRASP_M, 0.0, 0.0])}
    after = {"SquareNut": seen(None), "RoundNut": seen(None)}
    assert not held_verdict("SquareNut", before, after, A).wrong


def test_a_held_objects_own_keypoints_say_nothing() -> None:
    """SEA Net aims a held object's channels at the other nut, or anywhere: only where objects were counts."""
    before = {"SquareNut": seen(A), "RoundNut": seen(B)}
    for garbage in (B, np.array([0.3, 0.44, 0.9]), A):
        after = {"SquareNut": seen(garbage), "RoundNut": seen(B)}
        assert not held_verdict("SquareNut", before, after, A).wrong


def test_unseen_objects_say_nothing() -> None:
    nothing = {"SquareNut": seen(None), "RoundNut": seen(None)}
    assert not held_verdict("SquareNut", nothing, nothing, A).wrong


def test_only_surface_keypoints_say_where_an_object_is(nut_scene) -> None:
    """A hole's centre is put on the table plane: it is left out."""
    names = object_keypoint_names(nut_scene.task, "SquareNut")
    assert names == ("SquareNut_handle",)
    assert all(nut_scene.task.keypoints[nut_scene.task.keypoint_index(n)].plane_z_m is None for n in names)


def test_an_object_the_robot_placed_is_no_candidate() -> None:
    """SEA Net aims a placed nut's channel at the nut still to pick: both seen at the grasp, one gone after."""
    before = {"SquareNut": seen(B), "RoundNut": seen(B)}
    after = {"SquareNut": seen(A), "RoundNut": seen(A)}
    assert held_verdict("RoundNut", before, after, B).left_its_place == "SquareNut"
    assert not held_verdict("RoundNut", before, after, B, placed=("SquareNut",)).wrong
