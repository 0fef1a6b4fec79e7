"""Whether the open hand keeps clear of fixed obstacles (pegs) at an arm configuration.

The hand is every collision geom the arm's last joint carries (hand, fingers,
pads), fingers open. The obstacles are bodies without joints, children of the
world, whose poses the caller gives: the scene generator its own sample, the
loop what perception saw. The check runs on a private copy of the model, so the
live model and simulation are never touched, and uses MuJoCo's exact geom
distances (:func:`mujoco.mj_geomDistance`), not a simplified hand.
"""

from __future__ import annotations

import copy
from collections.abc import Mapping, Sequence

import mujoco
import numpy as np

from controllers.errors import InvalidConfig, InvalidTarget
from controllers.robot import BoundRobot

#: A hand that comes closer than this to an obstacle is taken as hitting it (the default).
CLEARANCE_M = 0.005


class HandClearance:
    """The open hand against named obstacle bodies.

    Args:
        robot: the bound robot (its model is copied once here).
        obstacle_bodies: the obstacles' body names (bodies without joints, children of the world).
        clearance_m: the least distance that counts as clear.

    Raises:
        InvalidConfig: an unknown body, or one that moves on a joint or hangs off another body.
    """

    def __init__(self, robot: BoundRobot, obstacle_bodies: Sequence[str], clearance_m: float = CLEARANCE_M) -> None:
        if not (np.isfinite(clearance_m) and clearance_m > 0):
            raise InvalidConfig(f"clearance {clearance_m!r} m must be a positive number")
        self.robot, self.clearance_m = robot, float(clearance_m)
        self.model = model = copy.deepcopy(robot.model)
        self.data = mujoco.MjData(model)
        self.data.qpos[:] = model.qpos0
        self.data.qpos[robot.gripper_qpos_adr] = robot.open_ctrl  # position servos: the open fingers' joints
        self.bodies: dict[str, int] = {}
        for name in obstacle_bodies:
            b = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name)
            if b < 0:
                raise InvalidConfig(f"obstacle body {name!r} is not in the model")
            if model.body_jntnum[b] or model.body_parentid[b] != 0:
                raise InvalidConfig(f"obstacle body {name!r} must be fixed to the world (no joint, no parent body)")
            self.bodies[name] = b
        wrist = int(model.jnt_bodyid[robot.arm_joint_ids[-1]])
        collides = [g for g in range(model.ngeom) if model.geom_contype[g] | model.geom_conaffinity[g]]
        self.hand = [g for g in collides if _under(model, int(model.geom_bodyid[g]), wrist)]
        self.obstacle_geoms = [(g, mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, int(model.geom_bodyid[g])))
                               for g in collides if int(model.geom_bodyid[g]) in self.bodies.values()]

    def set_poses(self, poses: Mapping[str, tuple[np.ndarray, np.ndarray]]) -> None:
        """Put obstacles where the caller knows them: name -> (body origin (3,) world m, orientation as a unit
        quaternion (4,) w, x, y, z). An obstacle left out keeps its last pose (at first, as compiled)."""
        for name, (pos, quat) in poses.items():
            p, qt = np.asarray(pos, dtype=float), np.asarray(quat, dtype=float)
            if (name not in self.bodies or p.shape != (3,) or qt.shape != (4,) or not np.all(np.isfinite(p))
                    or not np.all(np.isfinite(qt)) or not np.isclose(np.linalg.norm(qt), 1.0, atol=1e-6)):
                raise InvalidTarget(f"obstacle pose {name!r}: ({p!r}, {qt!r}) is not a known obstacle at a finite "
                                    "position and a unit quaternion")
            self.model.body_pos[self.bodies[name]] = p
            self.model.body_quat[self.bodies[name]] = qt

    def top_z_m(self) -> float:
        """The highest point of any obstacle where it now stands, world z, m (from each geom's bounding box)."""
        mujoco.mj_kinematics(self.model, self.data)
        top = -np.inf
        for g, _ in self.obstacle_geoms:
            centre, half = self.model.geom_aabb[g, :3], self.model.geom_aabb[g, 3:]
            R = self.data.geom_xmat[g].reshape(3, 3)
            top = max(top, float(self.data.geom_xpos[g, 2] + R[2] @ centre + np.abs(R[2]) @ half))
        return top

    def hit(self, q_arm_rad: np.ndarray) -> str | None:
        """The obstacle the open hand at arm configuration ``q_arm_rad`` comes within the clearance of, or None."""
        self.data.qpos[self.robot.arm_qpos_adr] = q_arm_rad
        mujoco.mj_kinematics(self.model, self.data)
        fromto = np.zeros(6)
        for a in self.hand:
            for b, name in self.obstacle_geoms:
                if mujoco.mj_geomDistance(self.model, self.data, a, b, self.clearance_m, fromto) < self.clearance_m:
                    return name
        return None

    def hit_path(self, q_path_rad: np.ndarray, stride: int = 2) -> str | None:
        """The first obstacle the hand hits along a path of arm configurations ((N, n_arm): every ``stride``-th
        row, and the last), or None."""
        q_path_rad = np.asarray(q_path_rad, dtype=float)
        for i in [*range(0, len(q_path_rad) - 1, stride), len(q_path_rad) - 1]:
            hit = self.hit(q_path_rad[i])
            if hit is not None:
                return hit
        return None


def _under(model: mujoco.MjModel, body: int, root: int) -> bool:
    while body > 0:
        if body == root:
            return True
        body = int(model.body_parentid[body])
    return False


__all__ = ["CLEARANCE_M", "HandClearance"]
