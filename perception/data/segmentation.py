"""Segmenting demonstrations by gripper state (the thesis's Algorithms 1 and 2).

A demonstration's gripper closes once per pick and opens once per place, so
the change points of the (filtered) gripper state cut it into sub-task
segments: before the first close is "pick the first object", from there to
the next open is "place it", and so on. Each segment's index is its class.

Reading of the thesis's text, written down here because its pseudo-code is
ambiguous:

- Algorithm 1 says "save indices where the change in state is greater than
  0"; with a binary state that opens and closes, a change either way starts a
  new segment, so both signs are change points (``|S| > 0``).
- Algorithm 2's intent (its index arithmetic is garbled in the text) is: a
  state that does not persist for ``window`` frames after a change is noise
  (an unintended actuation, a re-grasp of the same object) and is replaced by
  the state before the change. We apply that to every change point, earliest
  first, until no short run remains; a final run shorter than the window at
  the very end of a demonstration is kept (the demonstration stops there).
"""

from __future__ import annotations

import numpy as np

CLOSED_OPENING_FRACTION = 0.8
"""Fingers under this fraction of their fully open opening are closing or closed: the gripper state
demonstrations are cut at (:mod:`hsim.demos.labelling`), and the flag SEA Net's class head reads
beside the opening itself (``SeaNetConfig.gripper_input``)."""


def gripper_closed(opening_fraction: np.ndarray | float) -> np.ndarray:
    """Whether fingers at ``opening_fraction`` of fully open are closing or closed."""
    return np.asarray(opening_fraction) < CLOSED_OPENING_FRACTION


def change_points(gripper_state: np.ndarray) -> np.ndarray:
    """Algorithm 1: frame indices i where gs[i] != gs[i-1].

    Args:
        gripper_state: (T,) int or bool array, 1 = closed, 0 = open.
    Returns:
        (M,) int64 sorted indices in [1, T).
    """
    gs = np.asarray(gripper_state).astype(np.int64).reshape(-1)
    if gs.size < 2:
        return np.zeros(0, dtype=np.int64)
    return (np.nonzero(np.diff(gs) != 0)[0] + 1).astype(np.int64)


def filter_gripper_state(gripper_state: np.ndarray, window: int) -> np.ndarray:
    """Algorithm 2: remove actuations that last fewer than ``window`` frames.

    Args:
        gripper_state: (T,) binary gripper state.
        window: tau, the shortest run (frames) that counts as a real actuation.
    Returns:
        (T,) filtered state, same dtype as the input.
    """
    if window < 1:
        raise ValueError(f"window must be >= 1 frame, got {window}")
    gs = np.asarray(gripper_state).reshape(-1).copy()
    while True:
        changed = False
        cps = change_points(gs)
        bounds = np.concatenate([cps, [gs.size]])
        for start, end in zip(bounds[:-1], bounds[1:]):
            if end == gs.size:  # the last run ends with the demonstration, keep it
                break
            if end - start < window:
                gs[start:end] = gs[start - 1]
                changed = True
                break
        if not changed:
            return gs


def segment_labels(gripper_state: np.ndarray, window: int, num_classes: int) -> np.ndarray:
    """Class label of every frame: the index of its segment, capped at ``num_classes - 1``.

    With sub-tasks (pick A, place A, pick B, place B) plus a final "done"
    class, ``num_classes`` is 5 and the frames after the last release are 4.

    Returns:
        (T,) int64 labels.
    """
    filtered = filter_gripper_state(gripper_state, window)
    labels = np.zeros(filtered.size, dtype=np.int64)
    for k, cp in enumerate(change_points(filtered)):
        labels[cp:] = min(k + 1, num_classes - 1)
    return labels


def agreement(labels: np.ndarray, reference: np.ndarray) -> float:
    """Fraction of frames whose label equals the reference (e.g. the expert's own phases)."""
    labels, reference = np.asarray(labels), np.asarray(reference)
    if labels.shape != reference.shape:
        raise ValueError(f"shapes differ: {labels.shape} vs {reference.shape}")
    return float(np.mean(labels == reference)) if labels.size else 1.0
