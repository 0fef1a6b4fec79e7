"""Where an episode's reset puts things: fixtures (pegs) first, then the objects, none overlapping.

robosuite's ``UniformRandomSampler``, extended as MimicGen's wide resets need it:
every fixture (a body without a joint, :class:`hsim.world.task.FixtureSpec`) is drawn
uniformly in its ranges and drawn again while it is closer than the task's
``min_fixture_distance_m`` (or its radius plus the other's) to a fixture already
placed; then every object is drawn in its ranges and drawn again while its
footprint overlaps a fixture's or an object's placed before it (robosuite's
test: horizontal radii, and the heights of the two objects). Up to
:data:`MAX_TRIES` draws per item, as robosuite. A draw rejected for an overlap
is counted, so that a run can report the rate.

One random stream per episode, ``default_rng(seed)``; a task without fixtures
draws exactly what robosuite's sampler (and hsim before fixtures) drew.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from hsim.errors import InvalidTask
from hsim.world.task import Task

MAX_TRIES = 5000


@dataclass(frozen=True)
class Placement:
    """One episode's draw.

    Attributes:
        fixtures: fixture name -> ((2,) x, y world metres, yaw about world z, radians).
        objects: object name -> ((3,) position world metres, (4,) quaternion wxyz) before settling.
        draws: positions drawn in all (fixtures and objects).
        overlap_rejections: draws rejected because they overlapped something placed before.
    """

    fixtures: dict[str, tuple[np.ndarray, float]] = field(default_factory=dict)
    objects: dict[str, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)
    draws: int = 0
    overlap_rejections: int = 0

    def as_dict(self) -> dict:
        return {"fixtures": {n: {"xy_m": [round(float(v), 5) for v in xy], "yaw_rad": round(float(yaw), 5)}
                             for n, (xy, yaw) in self.fixtures.items()},
                "draws": self.draws, "overlap_rejections": self.overlap_rejections}


def yaw_quat_wxyz(yaw_rad: float) -> np.ndarray:
    """Unit quaternion (w, x, y, z) of a rotation by ``yaw_rad`` about world z."""
    return np.array([math.cos(yaw_rad / 2.0), 0.0, 0.0, math.sin(yaw_rad / 2.0)])


def sample_placement(task: Task, seed: int) -> Placement:
    """The fixtures' and objects' placement of episode ``seed`` (see the module's docstring).

    Raises:
        InvalidTask: an item finds no place without overlap in :data:`MAX_TRIES` draws.
    """
    rng = np.random.default_rng(seed)
    draws = rejections = 0
    fixtures: dict[str, tuple[np.ndarray, float]] = {}
    radius = {f.name: f.horizontal_radius_m for f in task.fixtures}
    for f in task.fixtures:
        for _ in range(MAX_TRIES):
            xy = np.array([rng.uniform(*f.x_range_m) + f.reference_xy_m[0],
                           rng.uniform(*f.y_range_m) + f.reference_xy_m[1]])
            draws += 1
            if all(np.linalg.norm(xy - other) >= max(task.min_fixture_distance_m, radius[n] + f.horizontal_radius_m)
                   for n, (other, _yaw) in fixtures.items()):
                fixtures[f.name] = (xy, float(rng.uniform(*f.yaw_range_rad)))
                break
            rejections += 1
        else:
            raise InvalidTask(f"{task.source}: cannot place fixture {f.name!r} without overlap in {MAX_TRIES} tries")
    placed: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    specs = {o.name: o for o in task.objects}
    for obj in task.objects:
        p = obj.placement
        for _ in range(MAX_TRIES):
            x = rng.uniform(*p.x_range_m) + p.reference_pos_m[0]
            y = rng.uniform(*p.y_range_m) + p.reference_pos_m[1]
            z = p.reference_pos_m[2] + p.z_offset_m - p.bottom_offset_z_m
            draws += 1
            clear = all(math.hypot(x - xy[0], y - xy[1]) > p.horizontal_radius_m + radius[n]
                        for n, (xy, _yaw) in fixtures.items())
            for other_name, (pos, _q) in placed.items():
                q = specs[other_name].placement
                if (math.hypot(x - pos[0], y - pos[1]) <= q.horizontal_radius_m + p.horizontal_radius_m
                        and z - pos[2] <= q.top_offset_z_m - p.bottom_offset_z_m):
                    clear = False
                    break
            if clear:
                yaw = rng.uniform(*p.yaw_range_rad)
                placed[obj.name] = (np.array([x, y, z]), yaw_quat_wxyz(yaw))
                break
            rejections += 1
        else:
            raise InvalidTask(f"{task.source}: cannot place {obj.name!r} without overlap in {MAX_TRIES} tries")
    return Placement(fixtures=fixtures, objects=placed, draws=draws, overlap_rejections=rejections)


__all__ = ["MAX_TRIES", "Placement", "sample_placement", "yaw_quat_wxyz"]
