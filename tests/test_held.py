"""The look after a pick (hsim.loop.held): which object the two frames say is in the hand, from geometry alone."""

from __future__ import annotations

import numpy as np

from hsim.loop.held import BELOW_HAND_M, held_verdict, object_keypoint_names
from hsim.targets import Targets3D

GRIP_NOW = np.array([0.0, 0.0, 1.0])
TABLE_Z = 0.83


def seen(*points) -> Targets3D:
    pts = np.array([p if p is not None else [np.nan] * 3 for p in points], dtype=float).reshape(-1, 3)
    return Targets3D(tuple(f"k{i}" for i in range(len(pts))), pts, np.all(np.isfinite(pts), axis=1))


A = np.array([0.0, 0.2, TABLE_Z])   # where the meant object stood
B = np.array([0.0, -0.2, TABLE_Z])  # where the other one stood


def test_the_meant_object_in_the_hand_agrees(nut_scene) -> None:
    before = {"SquareNut": seen(A), "RoundNut": seen(B)}
    after = {"SquareNut": seen(GRIP_NOW + [0.0, 0.0, 0.07]), "RoundNut": seen(B)}
    v = held_verdict(nut_scene.task, "SquareNut", before, after, A + [0, 0, 0.005], GRIP_NOW)
    assert not v.wrong and v.in_hand == "SquareNut" and v.left_its_place is None


def test_the_meant_object_left_on_the_table_is_wrong(nut_scene) -> None:
    before = {"SquareNut": seen(A), "RoundNut": seen(B)}
    after = {"SquareNut": seen(A), "RoundNut": seen(None)}
    v = held_verdict(nut_scene.task, "SquareNut", before, after, B, GRIP_NOW)
    assert v.wrong and v.meant_below_m > BELOW_HAND_M


def test_a_sighting_another_object_claims_is_no_evidence(nut_scene) -> None:
    """SEA Net aims a held nut's channels at the nut left on the table: both claim one spot."""
    before = {"SquareNut": seen(A), "RoundNut": seen(B)}
    after = {"SquareNut": seen(B + [0.005, 0.0, 0.0]), "RoundNut": seen(B)}
    v = held_verdict(nut_scene.task, "SquareNut", before, after, A, GRIP_NOW)
    assert not v.wrong and v.meant_below_m is None


def test_another_object_gone_from_where_the_fingers_closed_is_held(nut_scene) -> None:
    """The probe: the pick was aimed at the other nut (both seen there before); after the lift both channels
    point at the meant nut, still on the table; the other nut's spot is empty."""
    before = {"SquareNut": seen(B), "RoundNut": seen(B)}
    after = {"SquareNut": seen(A), "RoundNut": seen(A)}
    v = held_verdict(nut_scene.task, "SquareNut", before, after, B + [0.0, 0.008, 0.0], GRIP_NOW)
    assert v.wrong and v.left_its_place == "RoundNut" and v.in_hand == "RoundNut"
    # the same frames with the other nut still seen on its spot: it did not leave
    after["RoundNut"] = seen(B)
    assert held_verdict(nut_scene.task, "SquareNut", before, after, B, GRIP_NOW).left_its_place is None


def test_unseen_objects_say_nothing(nut_scene) -> None:
    nothing = {"SquareNut": seen(None), "RoundNut": seen(None)}
    v = held_verdict(nut_scene.task, "SquareNut", nothing, nothing, A, GRIP_NOW)
    assert not v.wrong and v.in_hand is None


def test_only_surface_keypoints_say_where_a_held_object_is(nut_scene) -> None:
    """A hole's centre is put on the table plane: it is left out."""
    names = object_keypoint_names(nut_scene.task, "SquareNut")
    assert names == ("SquareNut_handle",)
    assert all(nut_scene.task.keypoints[nut_scene.task.keypoint_index(n)].plane_z_m is None for n in names)
