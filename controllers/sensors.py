"""The robot's side of the simulation: what its own sensors read, what its actuators take.

:class:`RobotIO` is the one handle the controllers (and the loop's actions) hold
on the world while an episode runs. It reads what a real arm could know:

- joint encoders: arm joint positions and velocities, finger positions;
- joint efforts: the torques it commands and the actuator forces measured
  (``arm_command_Nm``, ``arm_effort_Nm``, ``finger_effort_N``);
- the wrist force-torque sensor (robosuite's ``gripper0_right_force_ee`` /
  ``torque_ee``), when the model has one;
- its own kinematics and dynamics: the grip site's pose by forward kinematics of
  the encoders, the arm's mass matrix and bias forces;
- the clock.

It writes the arm's torques and the gripper's command and steps the physics.
It never exposes object poses or MuJoCo's contact list: those are ground truth
(:mod:`hsim.world.truth`), for the oracle, labelling, diagnosis and the success rule.

Usage::

    io = RobotIO(robot, data)
    q = io.arm_q_rad()
    io.command(tau_Nm, gripper_ctrl)
    io.step(substeps, hook)
"""

from __future__ import annotations

from collections.abc import Callable

import mujoco
import numpy as np

from controllers.errors import ControllerError, SimulationDiverged
from controllers.robot import BoundRobot

#: Called after every control step with the robot's handle; returning False stops the motion. The loop's
#: hook (logging, the time limit) reads the simulation through its own reference, never through this one.
StepHook = Callable[["RobotIO"], bool]


class TruthUnavailable(ControllerError):
    """Something on the robot's side asked for ground truth (an object's pose, the contact list)."""


def wrist_sensor_id(model: mujoco.MjModel, robot: BoundRobot, kind: mujoco.mjtSensor) -> int:
    """The id of the first sensor of ``kind`` on a site carried by the arm's last link (-1: none)."""
    last_link = int(model.jnt_bodyid[robot.arm_joint_ids[-1]])
    for s in range(model.nsensor):
        if model.sensor_type[s] != kind or model.sensor_objtype[s] != mujoco.mjtObj.mjOBJ_SITE:
            continue
        b = int(model.site_bodyid[model.sensor_objid[s]])
        while b > 0 and b != last_link:
            b = int(model.body_parentid[b])
        if b == last_link:
            return s
    return -1


class RobotIO:
    """The robot's encoders, effort and wrist sensors, its actuators and the clock, over one episode's state.

    Args:
        robot: the bound robot.
        data: the simulation state it lives in. Kept private: read only through the methods here.
    """

    __slots__ = ("robot", "_state", "_step_physics", "_diverged", "_force_adr", "_torque_adr", "_arm_block")

    def __init__(self, robot: BoundRobot, data: mujoco.MjData) -> None:
        self.robot = robot
        model = robot.model
        self._state = data
        # The simulator's own handles (stepping, its integrity), closed over rather than kept as attributes.
        self._step_physics = lambda n: mujoco.mj_step(model, data, nstep=n)
        self._diverged = lambda: not (np.all(np.isfinite(data.qpos)) and np.all(np.isfinite(data.qvel)))
        f = wrist_sensor_id(model, robot, mujoco.mjtSensor.mjSENS_FORCE)
        t = wrist_sensor_id(model, robot, mujoco.mjtSensor.mjSENS_TORQUE)
        self._force_adr = -1 if f < 0 else int(model.sensor_adr[f])
        self._torque_adr = -1 if t < 0 else int(model.sensor_adr[t])
        self._arm_block = np.ix_(robot.arm_dof_adr, robot.arm_dof_adr)  # the arm's rows and columns of M

    def __getattr__(self, name: str) -> object:
        raise TruthUnavailable(f"the robot has no sensor {name!r}: object poses and contacts are ground truth "
                               "(hsim.world.truth), not something the controllers may read")

    # -- the clock ----------------------------------------------------------------------
    @property
    def time_s(self) -> float:
        """Simulated time, s."""
        return float(self._state.time)

    # -- encoders -----------------------------------------------------------------------
    def arm_q_rad(self) -> np.ndarray:
        """(n_arm,) arm joint positions, rad (a copy)."""
        return self._state.qpos[self.robot.arm_qpos_adr].copy()

    def arm_qd_rad_s(self) -> np.ndarray:
        """(n_arm,) arm joint velocities, rad/s (a copy)."""
        return self._state.qvel[self.robot.arm_dof_adr].copy()

    def finger_q_m(self) -> np.ndarray:
        """(n_grip,) finger joint positions, m (a copy)."""
        return self._state.qpos[self.robot.gripper_qpos_adr].copy()

    def finger_opening_m(self) -> float:
        """Total distance the fingers are apart from fully closed, m (sum of |finger joint|)."""
        return float(np.sum(np.abs(self._state.qpos[self.robot.gripper_qpos_adr])))

    # -- efforts ------------------------------------------------------------------------
    def arm_command_Nm(self) -> np.ndarray:
        """(n_arm,) torques last commanded to the arm's motors, N m."""
        return self._state.ctrl[self.robot.arm_actuator_ids].copy()

    def arm_effort_Nm(self) -> np.ndarray:
        """(n_arm,) torques the arm's motors apply (measured), N m."""
        return self._state.actuator_force[self.robot.arm_actuator_ids].copy()

    def finger_effort_N(self) -> np.ndarray:
        """(n_grip,) forces the finger actuators apply, N (a finger held off its goal by something pushes)."""
        return self._state.actuator_force[self.robot.gripper_actuator_ids].copy()

    def gripper_command(self) -> np.ndarray:
        """(n_grip,) the gripper command held now."""
        return self._state.ctrl[self.robot.gripper_actuator_ids].copy()

    # -- the wrist sensor -----------------------------------------------------------------
    @property
    def has_wrist_sensor(self) -> bool:
        return self._force_adr >= 0 and self._torque_adr >= 0

    def wrist_force_N(self) -> np.ndarray:
        """(3,) the wrist force-torque sensor's force, N, in its site's frame (zeros without one)."""
        return self._sensor3(self._force_adr)

    def wrist_torque_Nm(self) -> np.ndarray:
        """(3,) the wrist sensor's torque, N m, in its site's frame (zeros without one)."""
        return self._sensor3(self._torque_adr)

    def _sensor3(self, adr: int) -> np.ndarray:
        """(3,) a copy of the sensor reading at ``adr`` in ``sensordata`` (zeros for -1: no such sensor)."""
        return np.zeros(3) if adr < 0 else self._state.sensordata[adr:adr + 3].copy()

    # -- the robot's own model ------------------------------------------------------------
    def grip_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """(pos_world_m (3,), R_world_grip (3, 3)) of the grip site: forward kinematics of the encoders."""
        i = self.robot.grip_site_id
        return self._state.site_xpos[i].copy(), self._state.site_xmat[i].reshape(3, 3).copy()

    def arm_dynamics(self, M_full: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The arm's mass matrix and bias at its joint state.

        Args:
            M_full: (nv, nv) scratch array the full mass matrix is written into.
        Returns:
            M_arm (n_arm, n_arm), armature included; bias_arm (n_arm,): gravity, Coriolis and
            centrifugal torques less the passive (damping, spring) ones, N m.
        """
        r, d = self.robot, self._state
        mujoco.mj_fullM(r.model, M_full, d.qM)
        dof = r.arm_dof_adr
        return M_full[self._arm_block], d.qfrc_bias[dof] - d.qfrc_passive[dof]

    # -- actuation ------------------------------------------------------------------------
    def command(self, arm_tau_Nm: np.ndarray, gripper_ctrl: np.ndarray) -> None:
        """Set the arm's torques (n_arm,) and the gripper's command (n_grip,), held until the next command."""
        d = self._state
        d.ctrl[self.robot.arm_actuator_ids] = arm_tau_Nm
        d.ctrl[self.robot.gripper_actuator_ids] = gripper_ctrl

    def step(self, substeps: int, hook: StepHook | None = None) -> bool:
        """Advance the physics ``substeps`` steps, then call ``hook``; False when the hook says stop.

        Raises:
            SimulationDiverged: the simulation's state became non-finite (a failure of the simulator,
                reported as the simulator reports it).
        """
        self._step_physics(substeps)  # one call for the control period: the same steps, less Python
        if self._diverged():
            raise SimulationDiverged(f"simulation state became non-finite at t = {self.time_s:.3f} s")
        return hook is None or hook(self) is not False
