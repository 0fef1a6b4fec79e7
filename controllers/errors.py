"""controllers' exceptions: one root, each named after the condition it reports.

``controllers`` cannot import hsim, so it has its own root,
:class:`ControllerError`; hsim maps these onto its own failures (a primitive
reports them as a failed :class:`~controllers.primitives.PrimitiveResult` with
the message as its reason). Messages name the bad value.
"""

from __future__ import annotations


class ControllerError(Exception):
    """Root of every error the controllers package raises on purpose."""


class InvalidConfig(ControllerError):
    """A configuration value is out of its valid range, or names something the model lacks."""


class InvalidTarget(ControllerError):
    """A target is nonsense before any solving: NaN, below the table, outside the workspace."""


class TargetUnreachable(ControllerError):
    """IK did not converge to a (sane) target within tolerance; the message holds the residual."""


class GraspFailed(ControllerError):
    """The gripper closed without holding the object (closed fully, or no contact)."""


class TrackingAborted(ControllerError):
    """The caller's step hook asked to stop (returned False), e.g. on a time limit."""


class SimulationDiverged(ControllerError):
    """The simulated state became non-finite while tracking."""
