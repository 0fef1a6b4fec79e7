"""The robot's names, as a typed config, and their ids in a compiled model.

:class:`RobotConfig` is built by the caller from plain strings (hsim's task
data holds them); :func:`bind` resolves it against a ``mujoco.MjModel`` into a
:class:`BoundRobot` holding ids, addresses and joint / actuator ranges, so the
rest of the package never looks a name up again.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import mujoco
import numpy as np

from controllers.errors import InvalidConfig

#: robosuite's Panda gripper: finger_joint1 in [0, 0.04] m, finger_joint2 in [-0.04, 0] m.
PANDA_GRIPPER_OPEN_CTRL = (0.04, -0.04)
PANDA_GRIPPER_CLOSED_CTRL = (0.0, 0.0)


def _names(value: Sequence[str], what: str) -> tuple[str, ...]:
    if isinstance(value, str) or not all(isinstance(v, str) and v for v in value):
        raise InvalidConfig(f"RobotConfig.{what} must be a sequence of non-empty names, got {value!r}")
    return tuple(value)


def _floats(value: Sequence[float], what: str) -> tuple[float, ...]:
    try:
        out = tuple(float(v) for v in value)
    except (TypeError, ValueError):
        raise InvalidConfig(f"RobotConfig.{what} must be a sequence of numbers, got {value!r}") from None
    if not all(np.isfinite(out)):
        raise InvalidConfig(f"RobotConfig.{what} must be finite, got {value!r}")
    return out


@dataclass(frozen=True)
class RobotConfig:
    """Names of an arm + parallel gripper in an MJCF model, and its gripper commands.

    Attributes:
        arm_joints: hinge joints of the arm, base to wrist (7 for the Panda).
        arm_actuators: torque actuators of those joints, same order.
        gripper_joints: finger slide joints.
        gripper_actuators: finger position actuators, same order.
        finger_bodies: bodies whose geoms touch a grasped object.
        grip_site: site between the fingertips; its z axis points out of the hand,
            its x axis is the fingers' closing direction.
        init_qpos: the arm's initial (and comfortable) configuration, rad, (n_arm,).
        base_body: the arm's base body (workspace centre), or None.
        gripper_open_ctrl / gripper_closed_ctrl: actuator ctrl values, one per
            gripper actuator (metres of finger travel for robosuite's Panda gripper).
    """

    arm_joints: tuple[str, ...]
    arm_actuators: tuple[str, ...]
    gripper_joints: tuple[str, ...]
    gripper_actuators: tuple[str, ...]
    finger_bodies: tuple[str, ...]
    grip_site: str
    init_qpos: tuple[float, ...]
    base_body: str | None = None
    gripper_open_ctrl: tuple[float, ...] = PANDA_GRIPPER_OPEN_CTRL
    gripper_closed_ctrl: tuple[float, ...] = PANDA_GRIPPER_CLOSED_CTRL

    def __post_init__(self) -> None:
        for name in ("arm_joints", "arm_actuators", "gripper_joints", "gripper_actuators", "finger_bodies"):
            object.__setattr__(self, name, _names(getattr(self, name), name))
        for name in ("init_qpos", "gripper_open_ctrl", "gripper_closed_ctrl"):
            object.__setattr__(self, name, _floats(getattr(self, name), name))
        if not isinstance(self.grip_site, str) or not self.grip_site:
            raise InvalidConfig(f"RobotConfig.grip_site must be a site name, got {self.grip_site!r}")
        n = len(self.arm_joints)
        if n == 0:
            raise InvalidConfig("RobotConfig.arm_joints is empty")
        if len(self.arm_actuators) != n or len(self.init_qpos) != n:
            raise InvalidConfig(
                f"RobotConfig: {n} arm joints but {len(self.arm_actuators)} arm actuators "
                f"and {len(self.init_qpos)} init_qpos values; they must match"
            )
        g = len(self.gripper_actuators)
        if len(self.gripper_open_ctrl) != g or len(self.gripper_closed_ctrl) != g:
            raise InvalidConfig(
                f"RobotConfig: {g} gripper actuators but open ctrl {self.gripper_open_ctrl} "
                f"and closed ctrl {self.gripper_closed_ctrl}; one value per actuator"
            )

    @classmethod
    def from_mapping(cls, d: Mapping[str, Any]) -> RobotConfig:
        """Build from a plain mapping such as the ``robot`` block of hsim's task JSON.

        Unknown keys are ignored; missing required ones raise :class:`InvalidConfig`.
        """
        keys = ("arm_joints", "arm_actuators", "gripper_joints", "gripper_actuators", "finger_bodies",
                "grip_site", "init_qpos")
        missing = [k for k in keys if k not in d]
        if missing:
            raise InvalidConfig(f"robot config lacks {missing}")
        kw: dict[str, Any] = {k: d[k] for k in keys}
        for k in ("base_body", "gripper_open_ctrl", "gripper_closed_ctrl"):
            if k in d and d[k] is not None:
                kw[k] = d[k]
        return cls(**kw)


@dataclass(frozen=True, eq=False)
class BoundRobot:
    """A :class:`RobotConfig` resolved against one model.

    Attributes (arrays are int ids / addresses or float64 ranges):
        arm_qpos_adr, arm_dof_adr, arm_actuator_ids: (n_arm,)
        arm_q_min_rad, arm_q_max_rad: (n_arm,) joint ranges.
        arm_ctrl_min, arm_ctrl_max: (n_arm,) actuator ctrlrange (N m for torque motors).
        gripper_qpos_adr, gripper_actuator_ids: (n_grip,)
        finger_body_ids: (n_fingers,); finger_geom_ids: one int array per finger body.
        grip_site_id, base_body_id (-1 when not configured).
        init_qpos: (n_arm,) rad.
    """

    config: RobotConfig
    model: mujoco.MjModel
    arm_joint_ids: np.ndarray
    arm_qpos_adr: np.ndarray
    arm_dof_adr: np.ndarray
    arm_actuator_ids: np.ndarray
    arm_q_min_rad: np.ndarray
    arm_q_max_rad: np.ndarray
    arm_ctrl_min: np.ndarray
    arm_ctrl_max: np.ndarray
    gripper_qpos_adr: np.ndarray
    gripper_actuator_ids: np.ndarray
    finger_body_ids: np.ndarray
    finger_geom_ids: tuple[np.ndarray, ...]
    grip_site_id: int
    base_body_id: int
    init_qpos: np.ndarray = field(repr=False)

    @property
    def n_arm(self) -> int:
        return len(self.arm_qpos_adr)

    @property
    def open_ctrl(self) -> np.ndarray:
        return np.array(self.config.gripper_open_ctrl)

    @property
    def closed_ctrl(self) -> np.ndarray:
        return np.array(self.config.gripper_closed_ctrl)

    def within_limits(self, q: np.ndarray, tol_rad: float = 0.0) -> bool:
        """Whether arm configuration ``q`` (n_arm,) lies inside the joint ranges (+ tol)."""
        return bool(np.all(q >= self.arm_q_min_rad - tol_rad) and np.all(q <= self.arm_q_max_rad + tol_rad))


def bind(config: RobotConfig, model: mujoco.MjModel) -> BoundRobot:
    """Resolve every name of ``config`` in ``model``.

    Raises:
        InvalidConfig: a name is missing, an arm joint is not a limited hinge,
            or an arm actuator does not drive its joint.
    """

    def lookup(obj: mujoco.mjtObj, kind: str, name: str) -> int:
        i = mujoco.mj_name2id(model, obj, name)
        if i < 0:
            raise InvalidConfig(f"RobotConfig names {kind} {name!r}, which the model does not have")
        return i

    J = mujoco.mjtObj.mjOBJ_JOINT
    A = mujoco.mjtObj.mjOBJ_ACTUATOR
    arm_j = np.array([lookup(J, "joint", n) for n in config.arm_joints])
    for jid, name in zip(arm_j, config.arm_joints):
        if model.jnt_type[jid] != mujoco.mjtJoint.mjJNT_HINGE or not model.jnt_limited[jid]:
            raise InvalidConfig(f"arm joint {name!r} must be a limited hinge joint")
    arm_a = np.array([lookup(A, "actuator", n) for n in config.arm_actuators])
    for aid, jid, name in zip(arm_a, arm_j, config.arm_actuators):
        if model.actuator_trntype[aid] != mujoco.mjtTrn.mjTRN_JOINT or model.actuator_trnid[aid, 0] != jid:
            raise InvalidConfig(f"arm actuator {name!r} does not drive joint {model.joint(int(jid)).name!r}")
    grip_j = np.array([lookup(J, "joint", n) for n in config.gripper_joints], dtype=int)
    grip_a = np.array([lookup(A, "actuator", n) for n in config.gripper_actuators], dtype=int)
    fingers = np.array([lookup(mujoco.mjtObj.mjOBJ_BODY, "body", n) for n in config.finger_bodies], dtype=int)
    finger_geoms = tuple(np.flatnonzero(model.geom_bodyid == b) for b in fingers)
    site = lookup(mujoco.mjtObj.mjOBJ_SITE, "site", config.grip_site)
    base = lookup(mujoco.mjtObj.mjOBJ_BODY, "body", config.base_body) if config.base_body else -1
    q0 = np.array(config.init_qpos)
    lo, hi = model.jnt_range[arm_j, 0].copy(), model.jnt_range[arm_j, 1].copy()
    if np.any(q0 < lo) or np.any(q0 > hi):
        raise InvalidConfig(f"RobotConfig.init_qpos {config.init_qpos} is outside the joint ranges {lo} .. {hi}")
    ctrl = model.actuator_ctrlrange[arm_a]
    limited = model.actuator_ctrllimited[arm_a].astype(bool)
    return BoundRobot(
        config=config, model=model, arm_joint_ids=arm_j,
        arm_qpos_adr=model.jnt_qposadr[arm_j].copy(), arm_dof_adr=model.jnt_dofadr[arm_j].copy(),
        arm_actuator_ids=arm_a, arm_q_min_rad=lo, arm_q_max_rad=hi,
        arm_ctrl_min=np.where(limited, ctrl[:, 0], -np.inf), arm_ctrl_max=np.where(limited, ctrl[:, 1], np.inf),
        gripper_qpos_adr=model.jnt_qposadr[grip_j].copy(), gripper_actuator_ids=grip_a,
        finger_body_ids=fingers, finger_geom_ids=finger_geoms, grip_site_id=site, base_body_id=base,
        init_qpos=q0,
    )
