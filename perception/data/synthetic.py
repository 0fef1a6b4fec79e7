"""The thesis's synthetic datasets, drawn with OpenCV, deterministic from a seed.

* Dual Target (section 4.1): 224x224, a square *or* a circle, plus a pentagon
  and a triangle, no overlap. Keypoints (channel order): 0 = a point on the
  pentagon, 1 = a point on the triangle. Class 0 (square present) -> the
  pentagon's point is the target; class 1 (circle present) -> the triangle's.
* Sequential (section 6.2.1, Fig. 6.1): a square, a pentagon, a star and a
  triangle plus a red end-effector (EE) circle, 18 frames per demonstration,
  classes 0 pick square, 1 place square on pentagon, 2 pick star, 3 place star
  on triangle. Keypoints: the centres of square, pentagon, star, triangle.
* Simplified Sequential (section 6.4.1, Fig. 6.11): two objects and the EE.
  Keypoint 0 is the object to pick (a square or a star), keypoint 1 its goal
  (a pentagon or a triangle); class 0 = pick phase, class 1 = place phase.

Readings of the text that had to be chosen (the thesis leaves them open):

1. Dual Target's target "placed randomly on the object" is drawn into the
   image as a small green dot (radius 2 px) on *both* the pentagon and the
   triangle (Fig. 4.1 shows "the green point"): without a visible mark a
   random interior point cannot be located to 2 px, yet the thesis reports
   100 % at 2 px. The dot's centre is an integer pixel at least 5 px inside the
   shape. Which dot matters still depends only on the square/circle cue.
2. Shapes are filled, one fixed colour per shape type, random position and
   rotation, sizes about 25 px across (the YOLO baseline's fixed 25x25 box),
   on a light grey background. "No overlap": centres at least the sum of the
   radii plus 6 px apart, every shape fully inside the image.
3. Sequential frames: the 18 frames are split 5/4/5/4 over the four segments;
   within a segment the EE moves on a straight line from the segment's start
   (frame t=0) towards its goal (t=(n-1)/n), with +-1.5 px noise. A carried
   object is drawn under the EE at the EE centre; a placed object stays on its
   goal's centre (drawn smaller, on top). Keypoints are the objects' current
   centres, so a carried or placed square's keypoint moves with it.
4. Simplified Sequential: a demonstration is one pick-and-place of 10 frames
   (5 pick, 5 place), the two sequences (square -> pentagon, star -> triangle)
   alternate between demonstrations. 1000 training images = 100
   demonstrations; the test set is 500 images (50 demonstrations), as for Dual
   Target (the thesis does not give its size).
5. Pixel convention: (u, v) = (column, row), pixel centres at integers.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from perception.data.keypoint_data import KeypointDataset

IMAGE_SIZE_PX = 224
BACKGROUND_RGB = (235, 235, 235)
SHAPE_RGB: dict[str, tuple[int, int, int]] = {
    "square": (40, 90, 200),
    "circle": (200, 120, 30),
    "pentagon": (150, 60, 170),
    "triangle": (30, 150, 150),
    "star": (200, 180, 20),
}
MARKER_RGB = (0, 200, 0)
EE_RGB = (220, 20, 20)
EE_RADIUS_PX = 7
SHAPE_RADIUS_PX: dict[str, float] = {  # circumradius
    "square": 15.0, "circle": 12.5, "pentagon": 16.0, "triangle": 18.0, "star": 17.0,
}
SEQUENTIAL_FRAMES = 18
SEQUENTIAL_SEGMENTS = (5, 4, 5, 4)
SIMPLIFIED_FRAMES = (5, 5)


def shape_radius_px(kind: str, size: int) -> float:
    """Circumradius of a shape in an image of side ``size`` (sizes scale with the image)."""
    return SHAPE_RADIUS_PX[kind] * size / IMAGE_SIZE_PX


def shape_polygon(kind: str, center_uv: np.ndarray, radius_px: float, angle_rad: float) -> np.ndarray:
    """Vertices (n, 2) float64 of a regular shape; a circle is a 48-gon."""
    n_vertices = {"square": 4, "pentagon": 5, "triangle": 3, "circle": 48, "star": 10}[kind]
    t = angle_rad + 2.0 * math.pi * np.arange(n_vertices) / n_vertices
    r = np.full(n_vertices, radius_px)
    if kind == "star":
        r[1::2] = radius_px * 0.45
    return np.stack([center_uv[0] + r * np.cos(t), center_uv[1] + r * np.sin(t)], -1)


def draw_shape(image: np.ndarray, kind: str, center_uv: np.ndarray, radius_px: float,
               angle_rad: float, scale: float = 1.0) -> np.ndarray:
    """Fill a shape into ``image`` (H, W, 3) uint8 RGB in place; returns its polygon."""
    poly = shape_polygon(kind, center_uv, radius_px * scale, angle_rad)
    pts = np.round(poly * 16).astype(np.int32)  # 4 fractional bits
    cv2.fillPoly(image, [pts], SHAPE_RGB[kind], lineType=cv2.LINE_AA, shift=4)
    return poly


def _place(rng: np.random.Generator, radii: list[float], size: int, margin_px: float = 6.0,
           border_px: float = 3.0) -> np.ndarray:
    """Random non-overlapping centres (n, 2) for circles of the given radii."""
    margin_px *= size / IMAGE_SIZE_PX
    for _ in range(1_000):
        centers: list[np.ndarray] = []
        for r in radii:
            for _ in range(200):
                c = rng.uniform(r + border_px, size - 1 - r - border_px, size=2)
                if all(np.linalg.norm(c - o) >= r + ro + margin_px for o, ro in zip(centers, radii)):
                    centers.append(c)
                    break
            else:
                break
        if len(centers) == len(radii):
            return np.array(centers)
    raise RuntimeError("could not place shapes without overlap")  # unreachable for these sizes


def _point_inside(rng: np.random.Generator, poly: np.ndarray, inset_px: float = 5.0) -> np.ndarray:
    """A random integer pixel at least ``inset_px`` inside the polygon."""
    contour = poly.astype(np.float32).reshape(-1, 1, 2)
    lo, hi = poly.min(0), poly.max(0)
    for _ in range(2_000):
        p = np.round(rng.uniform(lo, hi)).astype(np.float64)
        if cv2.pointPolygonTest(contour, (float(p[0]), float(p[1])), True) >= inset_px:
            return p
    return np.round(poly.mean(0))


def _canvas(size: int) -> np.ndarray:
    return np.full((size, size, 3), BACKGROUND_RGB, np.uint8)


def _dual_target_image(rng: np.random.Generator, cue: str, size: int
                       ) -> tuple[np.ndarray, np.ndarray, dict]:
    kinds = [cue, "pentagon", "triangle"]
    centers = _place(rng, [shape_radius_px(k, size) for k in kinds], size)
    angles = rng.uniform(0, 2 * math.pi, size=3)
    scene = {"centers": centers, "angles": angles, "targets": []}
    image = _canvas(size)
    polys = [draw_shape(image, k, c, shape_radius_px(k, size), a) for k, c, a in zip(kinds, centers, angles)]
    inset = 5.0 * size / IMAGE_SIZE_PX
    targets = np.stack([_point_inside(rng, polys[1], inset), _point_inside(rng, polys[2], inset)])
    scene["targets"] = targets
    return image, targets, scene


def _draw_dual_target(scene: dict, cue: str, size: int) -> np.ndarray:
    image = _canvas(size)
    for k, c, a in zip([cue, "pentagon", "triangle"], scene["centers"], scene["angles"]):
        draw_shape(image, k, c, shape_radius_px(k, size), a)
    for t in scene["targets"]:
        cv2.circle(image, (int(t[0]), int(t[1])), 2, MARKER_RGB, -1, cv2.LINE_AA)
    return image


def dual_target(n_images: int, seed: int, size: int = IMAGE_SIZE_PX, paired: bool = False) -> KeypointDataset:
    """The Dual Target dataset.

    Args:
        n_images: number of images (even when ``paired``).
        seed: generator seed; the same seed gives the same bytes.
        paired: images 2i and 2i+1 share every position, angle and target dot
            and differ only in the cue (square vs circle) -- the test of Fig. 4.2.

    Returns:
        KeypointDataset, keypoints (pentagon point, triangle point), label 0 if
        a square is present else 1; ``groups`` = pair index when paired.
    """
    if n_images < 0 or (paired and n_images % 2):
        raise ValueError(f"n_images must be >= 0 (and even when paired), got {n_images}")
    rng = np.random.default_rng(seed)
    images, kps, labels, groups = [], [], [], []
    i = 0
    while len(images) < n_images:
        cue = "square" if (paired or rng.random() < 0.5) else "circle"
        _, targets, scene = _dual_target_image(rng, cue, size)
        cues = ("square", "circle") if paired else (cue,)
        for c in cues:
            images.append(_draw_dual_target(scene, c, size))
            kps.append(targets)
            labels.append(0 if c == "square" else 1)
            groups.append(i)
        i += 1
    n = len(images)
    return KeypointDataset(np.stack(images) if n else np.zeros((0, size, size, 3), np.uint8),
                           np.array(kps, np.float32).reshape(n, 2, 2), np.array(labels, np.int64),
                           np.ones((n, 2), bool), np.array(groups, np.int64), ("pentagon", "triangle"))


def _segment_path(rng: np.random.Generator, start: np.ndarray, goal: np.ndarray, n: int) -> list[np.ndarray]:
    return [start + (goal - start) * (j / n) + rng.uniform(-1.5, 1.5, 2) for j in range(n)]


def _draw_scene(size: int, objects: list[tuple[str, np.ndarray, float, float]], ee_uv: np.ndarray,
                carried: tuple[str, float] | None) -> np.ndarray:
    """objects: (kind, centre, angle, scale) drawn in order; carried: (kind, angle) drawn at the EE."""
    image = _canvas(size)
    for kind, c, a, s in objects:
        draw_shape(image, kind, c, shape_radius_px(kind, size), a, s)
    if carried is not None:
        draw_shape(image, carried[0], ee_uv, shape_radius_px(carried[0], size), carried[1], 0.8)
    cx, cy = int(round(ee_uv[0] * 16)), int(round(ee_uv[1] * 16))
    cv2.circle(image, (cx, cy), max(2, round(EE_RADIUS_PX * size / IMAGE_SIZE_PX)) * 16, EE_RGB, -1, cv2.LINE_AA, shift=4)
    return image


def _pick_place_frames(rng: np.random.Generator, size: int, pairs: list[tuple[str, str]],
                       segments: tuple[int, ...]) -> tuple[list[np.ndarray], list[np.ndarray], list[int], list[str]]:
    """Frames of one demonstration that picks pairs[i][0] and places it on pairs[i][1], in order.

    Returns images, keypoints (k, 2) per frame (k = 2 * len(pairs), order obj0, goal0, obj1, goal1...),
    labels (segment index), keypoint names.
    """
    kinds = [k for p in pairs for k in p]
    radii = [shape_radius_px(k, size) for k in kinds] + [(EE_RADIUS_PX + 2.0) * size / IMAGE_SIZE_PX]
    centers = _place(rng, radii, size)
    angles = list(rng.uniform(0, 2 * math.pi, size=len(kinds)))
    pos = {i: centers[i].copy() for i in range(len(kinds))}
    placed: dict[int, bool] = {i: False for i in range(len(kinds))}
    ee = centers[-1].copy()
    images, kps, labels = [], [], []
    for seg, n in enumerate(segments):
        pair, phase = divmod(seg, 2)
        obj, goal = 2 * pair, 2 * pair + 1
        target = pos[obj] if phase == 0 else pos[goal]
        for ee_uv in _segment_path(rng, ee, target, n):
            carrying = phase == 1
            if carrying:
                pos[obj] = ee_uv.copy()
            objects = [(kinds[i], pos[i], angles[i], 1.0) for i in range(len(kinds))
                       if not placed[i] and not (carrying and i == obj)]
            objects += [(kinds[i], pos[i], angles[i], 0.7) for i in range(len(kinds)) if placed[i]]
            images.append(_draw_scene(size, objects, ee_uv, (kinds[obj], angles[obj]) if carrying else None))
            kps.append(np.array([pos[i] for i in range(len(kinds))], np.float64))
            labels.append(seg)
        ee = target.copy()
        if phase == 1:
            pos[obj] = pos[goal].copy()
            placed[obj] = True
    return images, kps, labels, kinds


def sequential(n_demos: int, seed: int, size: int = IMAGE_SIZE_PX) -> KeypointDataset:
    """The Sequential dataset: n_demos x 18 frames; keypoints (square, pentagon, star, triangle); classes 0-3."""
    if n_demos < 0:
        raise ValueError(f"n_demos must be >= 0, got {n_demos}")
    rng = np.random.default_rng(seed)
    images, kps, labels, groups = [], [], [], []
    for d in range(n_demos):
        im, kp, lb, _ = _pick_place_frames(rng, size, [("square", "pentagon"), ("star", "triangle")],
                                           SEQUENTIAL_SEGMENTS)
        images += im
        kps += kp
        labels += lb
        groups += [d] * len(im)
    n = len(images)
    return KeypointDataset(np.stack(images) if n else np.zeros((0, size, size, 3), np.uint8),
                           np.array(kps, np.float32).reshape(n, 4, 2), np.array(labels, np.int64),
                           np.ones((n, 4), bool), np.array(groups, np.int64),
                           ("square", "pentagon", "star", "triangle"))


def simplified_sequential(n_demos: int, seed: int, size: int = IMAGE_SIZE_PX) -> KeypointDataset:
    """The Simplified Sequential dataset: n_demos x 10 frames; keypoints (object, goal); classes 0 pick, 1 place.

    Even demonstrations are square -> pentagon, odd ones star -> triangle.
    """
    if n_demos < 0:
        raise ValueError(f"n_demos must be >= 0, got {n_demos}")
    rng = np.random.default_rng(seed)
    images, kps, labels, groups = [], [], [], []
    for d in range(n_demos):
        pair = ("square", "pentagon") if d % 2 == 0 else ("star", "triangle")
        im, kp, lb, _ = _pick_place_frames(rng, size, [pair], SIMPLIFIED_FRAMES)
        images += im
        kps += kp
        labels += lb
        groups += [d] * len(im)
    n = len(images)
    return KeypointDataset(np.stack(images) if n else np.zeros((0, size, size, 3), np.uint8),
                           np.array(kps, np.float32).reshape(n, 2, 2), np.array(labels, np.int64),
                           np.ones((n, 2), bool), np.array(groups, np.int64), ("object", "goal"))
