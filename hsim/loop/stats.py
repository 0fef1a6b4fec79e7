"""The figures gathered over one episode (summary.json's per-episode ``stats``)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from controllers.primitives import PrimitiveResult
from hsim.loop.diagnosis import DecisionCheck


@dataclass
class EpisodeStats:
    """Figures gathered over one episode (for summary.json and the bars)."""

    decisions: int = 0
    primitives: list[dict[str, Any]] = field(default_factory=list)
    ik_wall_s: list[float] = field(default_factory=list)
    ruckig_wall_s: list[float] = field(default_factory=list)
    ik_max_pos_err_m: float = 0.0
    ik_max_rot_err_deg: float = 0.0
    max_torque_ratio: float = 0.0
    max_tracking_err_rad: float = 0.0
    clipped_steps: int = 0
    joint_limit_violation_rad: float = 0.0
    nan: bool = False
    wrong_object: int = 0  # picks the camera saw end with another object (or none) in the hand
    decision_latency_s: list[dict[str, float]] = field(default_factory=list)
    decision_checks: list[DecisionCheck] = field(default_factory=list)

    def add(self, res: PrimitiveResult) -> None:
        self.primitives.append({"name": res.name, "success": res.success, "failure": res.failure,
                                "sim_s": round(res.sim_s, 4), "wall_s": round(res.wall_s, 4)})
        self.ik_wall_s += res.ik_wall_s
        self.ruckig_wall_s += list(res.ruckig_wall_s)
        for r in res.ik:
            if r.converged:
                self.ik_max_pos_err_m = max(self.ik_max_pos_err_m, r.position_error_m)
                self.ik_max_rot_err_deg = max(self.ik_max_rot_err_deg, r.rotation_error_deg)
        t = res.tracking
        self.max_torque_ratio = max(self.max_torque_ratio, float(getattr(t, "max_torque_ratio", 0.0)))
        self.max_tracking_err_rad = max(self.max_tracking_err_rad, float(getattr(t, "max_error_rad", 0.0)))
        self.clipped_steps += int(getattr(t, "clipped_steps", 0))

    def as_dict(self) -> dict[str, Any]:
        def stats(v: list[float]) -> dict[str, float]:
            if not v:
                return {"n": 0}
            a = 1000.0 * np.asarray(v)
            return {"n": len(v), "mean_ms": round(float(a.mean()), 3), "max_ms": round(float(a.max()), 3)}

        lat: dict[str, Any] = {}
        if self.decision_latency_s:
            for key in self.decision_latency_s[0]:
                lat[key] = round(1000.0 * float(np.mean([d[key] for d in self.decision_latency_s])), 2)
        return {
            "decisions": self.decisions,
            "wrong_object": self.wrong_object,
            "primitives": self.primitives,
            "ik_time": stats(self.ik_wall_s),
            "ruckig_time": stats(self.ruckig_wall_s),
            "ik_max_pos_err_mm": round(1000 * self.ik_max_pos_err_m, 4),
            "ik_max_rot_err_deg": round(self.ik_max_rot_err_deg, 4),
            "max_torque_ratio": round(self.max_torque_ratio, 4),
            "max_tracking_err_rad": round(self.max_tracking_err_rad, 5),
            "clipped_steps": self.clipped_steps,
            "joint_limit_violation_rad": round(self.joint_limit_violation_rad, 6),
            "nan": self.nan,
            "decision_latency_ms": lat,
            "decision_latency_ms_each": [{k: round(1000.0 * float(v), 2) for k, v in d.items()}
                                         for d in self.decision_latency_s],
            "decisions_class_ok": sum(int(c.class_ok) for c in self.decision_checks),
            "max_keypoint_px_err": max((c.max_px_err for c in self.decision_checks
                                        if np.isfinite(c.max_px_err)), default=0.0),
        }
