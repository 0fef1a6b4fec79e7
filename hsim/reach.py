"""Whether the arm can do what a reset asks of it: the rejection test of wide resets.

MimicGen's wide resets (D1, D2) place nuts and pegs where the Panda cannot
always reach top-down. A sample is rejected, and its episode not run, when some
sub-task has no solution: a pick whose grasp (the side and wrist branch the
loop's pick would take; every waypoint: above, at and after the grasp) has no IK
solution or brings the open hand into a peg on its way down, or a place whose
waypoints (above the peg, at the release, retreated) have none at any hand turn
the peg allows, from that pick. The test solves the same
waypoints the primitives will (:meth:`controllers.MotionPrimitives.plan_pick`,
:meth:`~controllers.MotionPrimitives.plan_place`) from the parking posture, on
the simulator's keypoints right after the reset: it is the scene generator's
knowledge of its own sample, never the loop's, which still perceives everything.
"""

from __future__ import annotations

import mujoco
import numpy as np

from controllers import ControllerError, MotionPrimitives
from controllers.primitives import PickPlan
from hsim.actions.place import target_yaw_and_period
from hsim.task import Task
from hsim.truth import keypoint_pos_world

#: A grasp whose hand comes closer than this to a fixture (a peg) is taken as blocked by it.
CLEARANCE_M = 0.005


def unreachable_reason(model: mujoco.MjModel, data: mujoco.MjData, task: Task,
                       primitives: MotionPrimitives) -> str | None:
    """Why the arm cannot do a sub-task of the placement in ``data`` (one line), or None when it can do all."""
    if not task.fixtures:
        return None  # robosuite's own placement: every sample is run
    q0 = np.array(task.robot.init_qpos, dtype=float)
    kp = {k.name: k for k in task.keypoints}

    def point(name: str) -> np.ndarray:
        return keypoint_pos_world(model, data, kp[name])

    def place_target(obj: str) -> np.ndarray | None:
        for st in task.subtasks:
            if st.primitive == "place" and st.object == obj:
                return point(st.keypoints[0])
        return None

    clearance = _HandClearance(model, data, task, primitives)
    plans: dict[str, PickPlan] = {}
    for st in task.subtasks:
        if st.primitive == "pick":
            handle, center = point(st.keypoints[0]), point(st.keypoints[1])
            try:  # the grasp side and wrist branch the loop's pick takes, with the same hint of the place
                plans[st.object] = plan = primitives.plan_pick(q0, handle, center, task.object(st.object).grasp_offset_m,
                                                               place_target(st.object))
            except ControllerError as exc:
                return (f"{st.name}: no top-down grasp of {st.object} at {np.round(center, 3).tolist()} "
                        f"({_first(exc)})")
            blocked = next((hit for q in _descent(plan.q_pre, plan.q_grasp)
                            if (hit := clearance.hit(q)) is not None), None)
            if blocked is not None:
                return (f"{st.name}: no collision-free grasp of {st.object} at {np.round(center, 3).tolist()} "
                        f"(the hand would hit {blocked})")
        elif st.primitive == "place":
            peg = point(st.keypoints[0])
            yaw, period = target_yaw_and_period(task, st.keypoints, {n: point(n) for n in st.keypoints})
            plan = plans.get(st.object)
            if plan is None:
                continue  # no pick before it: nothing to check it from
            try:
                primitives.plan_place(plan.q_lift, peg, plan.grasp_record(), yaw, period)
            except ControllerError as exc:
                return f"{st.name}: no place of {st.object} over {np.round(peg, 3).tolist()} ({_first(exc)})"
    return None


class _HandClearance:
    """Whether the open hand (everything the arm's last joint carries) at an arm configuration comes within
    :data:`CLEARANCE_M` of a fixture, the objects as in ``data`` (the geoms and a scratch state made once)."""

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData, task: Task, primitives: MotionPrimitives) -> None:
        self.model, self.robot = model, primitives.robot
        self.scratch = mujoco.MjData(model)
        self.scratch.qpos[:] = data.qpos
        self.scratch.qpos[self.robot.gripper_qpos_adr] = self.robot.open_ctrl  # position servos: open fingers
        self.fixtures = {mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, f.body): f.name for f in task.fixtures}
        wrist = int(model.jnt_bodyid[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, task.robot.arm_joints[-1])])
        collides = [g for g in range(model.ngeom) if model.geom_contype[g] | model.geom_conaffinity[g]]
        self.hand = [g for g in collides if _under(model, int(model.geom_bodyid[g]), wrist)]
        self.fixed = [g for g in collides if int(model.geom_bodyid[g]) in self.fixtures]

    def hit(self, q: np.ndarray) -> str | None:
        """The fixture the hand at arm configuration ``q`` would touch, or None."""
        self.scratch.qpos[self.robot.arm_qpos_adr] = q
        mujoco.mj_kinematics(self.model, self.scratch)
        fromto = np.zeros(6)
        for a in self.hand:
            for b in self.fixed:
                if mujoco.mj_geomDistance(self.model, self.scratch, a, b, CLEARANCE_M, fromto) < CLEARANCE_M:
                    return self.fixtures[int(self.model.geom_bodyid[b])]
        return None


def _descent(q_from: np.ndarray, q_to: np.ndarray, steps: int = 4) -> list[np.ndarray]:
    """Arm configurations along the joint-space move from ``q_from`` to ``q_to`` (the last is ``q_to``)."""
    return [q_from + (q_to - q_from) * (i / steps) for i in range(1, steps + 1)]


def _under(model: mujoco.MjModel, body: int, root: int) -> bool:
    while body > 0:
        if body == root:
            return True
        body = int(model.body_parentid[body])
    return False


def _first(exc: Exception) -> str:
    text = str(exc).split(";")[0].strip()
    return text[:160]


__all__ = ["unreachable_reason"]
