"""Whether the arm can do what a reset asks of it: the rejection test of wide resets.

MimicGen's wide resets (D1, D2) place nuts and pegs where the Panda cannot
always reach. A sample is rejected, and its episode not run, when some object has
no pick the loop's pick would take (:func:`controllers.pick_choice.choose_pick`:
straight down, else leaning, every waypoint solved with the open hand clear of the
pegs on its way down) from which its place (above the peg, at the release,
retreated, at any hand turn the peg allows) solves too. The test solves the same
waypoints the primitives will, from the parking posture, on the simulator's
keypoints and peg poses right after the reset: it is the scene generator's
knowledge of its own sample, never the loop's, which still perceives everything.
"""

from __future__ import annotations

import mujoco
import numpy as np

from controllers import ControllerError, MotionPrimitives
from controllers.clearance import HandClearance
from controllers.pick_choice import PlaceGoal
from hsim.actions import ActionKind, action, next_place
from hsim.actions.place import target_yaw_and_period
from hsim.world.task import Task
from hsim.world.truth import keypoint_pos_world


def unreachable_reason(model: mujoco.MjModel, data: mujoco.MjData, task: Task, primitives: MotionPrimitives,
                       clearance: HandClearance | None = None) -> str | None:
    """Why the arm cannot do a sub-task of the placement in ``data`` (one line), or None when it can do all.

    ``clearance``: a checker of the task's fixtures to reuse (made here if None); its poses are set here."""
    if not task.fixtures:
        return None  # robosuite's own placement: every sample is run
    q0 = np.array(task.robot.init_qpos, dtype=float)
    kp = {k.name: k for k in task.keypoints}

    def point(name: str) -> np.ndarray:
        return keypoint_pos_world(model, data, kp[name])

    clearance = clearance or HandClearance(primitives.robot, [f.body for f in task.fixtures])
    bodies = {f.body: model.body(f.body).id for f in task.fixtures}  # the scene's load checked the names
    clearance.set_poses({name: (data.xpos[b].copy(), data.xquat[b].copy()) for name, b in bodies.items()})
    for i, st in enumerate(task.subtasks):
        act = action(st.primitive)
        if act.kind is not ActionKind.PICK:
            continue
        place = next_place(task, i)
        goal = None
        if place is not None:
            yaw, period = target_yaw_and_period(task, place.keypoints, {n: point(n) for n in place.keypoints})
            goal = PlaceGoal(place.target_world_m(point(place.keypoints[0])), yaw, period)
        points = [point(n) for n in st.keypoints]
        try:
            act.plan_reach(primitives, q0, points, task.object(st.object), goal, clearance)
        except ControllerError as exc:
            return (f"{st.name}: no pick of {st.object} at {np.round(points[-1], 3).tolist()} that its place can "
                    f"follow ({exc})")
    return None


__all__ = ["unreachable_reason"]
