"""The maths of Cartesian impedance control, as small pure functions (no simulator state).

Frames: ``world`` is MuJoCo's world frame; ``grip`` is the grip site's frame (z out of the hand, x the
fingers' closing direction); ``site`` is the wrist force-torque sensor's site. A 6-vector is
``(linear, angular)``: a pose error ``(m, rad)``, a twist ``(m/s, rad/s)``, a wrench ``(N, N m)``. A
Jacobian ``J_grip`` (6, n) maps joint velocities to the grip site's twist expressed in the grip frame.

The law (:func:`impedance_torque`) is the impedance form with the stiffness in physical units,

    tau = J_grip^T (K e_grip + D (v_des_grip - v_grip)) + bias + N^T tau_posture,

not the inertia-shaped operational-space form ``J^T Lambda (K e - D v)`` of robosuite's OSC: with K in N/m
and N m/rad the force the hand presses with against something rigid is ``K`` times the stretch of the
spring, whatever the arm's configuration, so a force limit and a stiffness mean the same thing everywhere.
The Cartesian inertia ``Lambda`` enters the damping (:func:`damping_matrix`: critical damping of the
hand's own inertia on each axis), the feedforward of the set point's planned acceleration ``a_des`` (zero
for a step and at rest, so it adds no force in contact), and the dynamically consistent null-space
projector ``N``.
"""

from __future__ import annotations

import math

import numpy as np


# -- rotations ------------------------------------------------------------------------------


def so3_log(R: np.ndarray) -> np.ndarray:
    """(3,) rotation vector (axis * angle, rad, angle in [0, pi]) of the rotation matrix ``R`` (3, 3)."""
    cos = float(np.clip(0.5 * (np.trace(R) - 1.0), -1.0, 1.0))
    angle = math.acos(cos)
    w = 0.5 * np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])  # sin(angle) * axis
    if angle < 1e-6:
        return w  # first order: sin(a) ~ a
    if angle < math.pi - 1e-4:
        return w * (angle / math.sin(angle))
    # Near pi the antisymmetric part vanishes: the axis is the column of R + I with the largest norm.
    S = R + np.eye(3)
    axis = S[:, int(np.argmax(np.linalg.norm(S, axis=0)))]
    axis = axis / np.linalg.norm(axis)
    if np.dot(axis, w) < 0:
        axis = -axis
    return axis * angle


def so3_exp(r: np.ndarray) -> np.ndarray:
    """(3, 3) rotation matrix of the rotation vector ``r`` (3,), rad (Rodrigues)."""
    angle = float(np.linalg.norm(r))
    S = np.array([[0.0, -r[2], r[1]], [r[2], 0.0, -r[0]], [-r[1], r[0], 0.0]])
    if angle < 1e-9:
        return np.eye(3) + S
    return np.eye(3) + (math.sin(angle) / angle) * S + ((1.0 - math.cos(angle)) / angle**2) * (S @ S)


# -- errors, twists and time scaling ------------------------------------------------------------


def pose_error_grip(pos_world_m: np.ndarray, R_world_grip: np.ndarray, target_pos_world_m: np.ndarray,
                    R_world_target: np.ndarray) -> np.ndarray:
    """(6,) error from the grip site's pose to the target's, in the grip frame: ``(R^T (p_t - p), log(R^T R_t))``.

    Position m, rotation vector rad (the rotation that takes the grip frame onto the target's, about axes
    of the grip frame).
    """
    R_T = R_world_grip.T
    return np.concatenate([R_T @ (target_pos_world_m - pos_world_m), so3_log(R_T @ R_world_target)])


def jacobian_in_grip(J_world: np.ndarray, R_world_grip: np.ndarray) -> np.ndarray:
    """(6, n) the grip site's Jacobian with both rows expressed in the grip frame, from (6, n) world rows."""
    R_T = R_world_grip.T
    return np.vstack([R_T @ J_world[:3], R_T @ J_world[3:]])


def min_jerk(tau: float) -> tuple[float, float, float]:
    """Minimum-jerk time scaling at normalised time ``tau`` (clamped to [0, 1]): ``(s, ds/dtau, d2s/dtau2)``.

    s goes 0 -> 1 with zero rate and acceleration at both ends; max ds/dtau 1.875, max |d2s/dtau2| 5.77.
    """
    t = min(max(tau, 0.0), 1.0)
    return (10 * t**3 - 15 * t**4 + 6 * t**5, 30 * t**2 - 60 * t**3 + 30 * t**4,
            60 * t - 180 * t**2 + 120 * t**3)


# -- the operational-space matrices ---------------------------------------------------------------


def cartesian_inertia(J_grip: np.ndarray, M_arm: np.ndarray,
                      min_eig: float = 1e-6) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The hand's Cartesian inertia ``Lambda = (J M^-1 J^T)^-1`` (6, 6), its square root, and ``M^-1`` (n, n).

    Eigenvalues of ``J M^-1 J^T`` below ``min_eig`` are floored (near a singularity the inertia along the
    lost direction is bounded instead of infinite). Units kg / kg m^2 blocks, grip frame.
    """
    M_inv = np.linalg.inv(M_arm)
    lam_inv = J_grip @ M_inv @ J_grip.T
    w, V = np.linalg.eigh(0.5 * (lam_inv + lam_inv.T))
    w = np.maximum(w, min_eig)
    return (V / w) @ V.T, (V / np.sqrt(w)) @ V.T, M_inv


def damping_matrix(stiffness: np.ndarray, damping_ratio: np.ndarray, lambda_sqrt: np.ndarray) -> np.ndarray:
    """(6, 6) damping of the factorisation design ``D = L^1/2 Z K^1/2 + K^1/2 Z L^1/2`` (grip frame).

    ``stiffness`` (6,) N/m, N m/rad; ``damping_ratio`` (6,); ``lambda_sqrt`` (6, 6) the square root of the
    Cartesian inertia. For one decoupled axis of mass m it is ``2 zeta sqrt(k m)``: critical damping at 1.
    """
    k_sqrt = np.sqrt(stiffness)
    A = lambda_sqrt * (damping_ratio * k_sqrt)[None, :]  # L^1/2 Z K^1/2
    return A + A.T


def nullspace_projector_T(J_grip: np.ndarray, lam: np.ndarray, M_inv: np.ndarray) -> np.ndarray:
    """(n, n) ``N^T = I - J^T Lambda J M^-1``: joint torques through it do not accelerate the hand."""
    return np.eye(J_grip.shape[1]) - J_grip.T @ lam @ J_grip @ M_inv


def posture_torque(q_rad: np.ndarray, qd_rad_s: np.ndarray, q_posture_rad: np.ndarray, stiffness_Nm_rad: float,
                   damping_ratio: float, M_arm: np.ndarray) -> np.ndarray:
    """(n,) joint-space spring-damper towards ``q_posture_rad``, N m; damping ``2 zeta sqrt(k M_ii)`` per joint."""
    d = 2.0 * damping_ratio * np.sqrt(stiffness_Nm_rad * np.diag(M_arm))
    return stiffness_Nm_rad * (q_posture_rad - q_rad) - d * qd_rad_s


def impedance_torque(J_grip: np.ndarray, wrench_grip: np.ndarray, bias_arm: np.ndarray, N_T: np.ndarray,
                     tau_posture: np.ndarray) -> np.ndarray:
    """(n,) ``tau = J^T F + bias + N^T tau_posture``, N m: ``wrench_grip`` (6,) in the grip frame (N, N m)."""
    return J_grip.T @ wrench_grip + bias_arm + N_T @ tau_posture


# -- the wrist sensor ------------------------------------------------------------------------


def hand_gravity_reading(mass_kg: float, com_site_m: np.ndarray, R_world_site: np.ndarray,
                         gravity_world_m_s2: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """What the wrist sensor reads with nothing touching the hand, at rest: ``(force_site_N, torque_site_Nm)``.

    MuJoCo's force and torque sensors read what the sensor's parent does on the carried subtree (the hand,
    mass ``mass_kg`` with its centre of mass at ``com_site_m`` (3,) in the site frame), so at rest they read
    minus its weight and minus the weight's moment about the site, in the site frame.
    """
    f_weight = mass_kg * (R_world_site.T @ gravity_world_m_s2)
    return -f_weight, -np.cross(com_site_m, f_weight)


def external_wrench_site(force_site_N: np.ndarray, torque_site_Nm: np.ndarray, rest_force_N: np.ndarray,
                         rest_torque_Nm: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The wrench the world applies to the hand, ``(force N, torque N m about the site)``, in the site frame.

    The reading less what the hand's own weight makes it read (:func:`hand_gravity_reading`), with the sign
    turned: the sensor reads the support of the subtree, so a table pushing the hand up reads downwards.
    Not compensated: the hand's inertial forces (mass * acceleration, ~0.5 N per m/s^2 for the Panda hand).
    """
    return -(force_site_N - rest_force_N), -(torque_site_Nm - rest_torque_Nm)
