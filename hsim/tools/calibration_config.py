"""The settings of ``hsim calibrate``: how the calibration views are made and solved.

:class:`CalibrationConfig` is a frozen, validated dataclass (a bad value raises
:class:`~hsim.errors.InvalidConfig` naming it); its fields are also the command's flags. Pass one to
:func:`hsim.tools.calibrate.calibrate_scene`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from hsim.errors import InvalidConfig
from perception.geometry.calibration import DISTORTION_MODELS, HAND_EYE_METHODS, Checkerboard


@dataclass(frozen=True)
class CalibrationConfig:
    """How the calibration views are made and solved.

    Attributes:
        num_poses: board views to collect (accepted ones), >= 5.
        seed: seed of the random arm configurations.
        render_scale: calibration images are rendered at this multiple of the task's
            camera resolution (finer corners), 1..8.
        board: the checkerboard.
        mount_body: the gripper body the board is fixed to (its frame is the "gripper"
            of the hand-eye calibration); None = the body of the task's grip site.
        board_pos_m: (3,) the board's centre in the mount body's frame, metres.
        board_quat_wxyz: (4,) the board frame's orientation in the mount body's frame.
            The default puts it beside the gripper, face towards the arm's wrist
            (upwards when the gripper points down).
        view_qpos: arm joint angles (radians) the inverse kinematics of each view starts
            from; ``None`` = the task's ``init_qpos``.
        board_width_fraction: (min, max) width of the board in the image as a fraction of
            the image width; sets the range of viewing distances.
        max_tilt_deg: largest tilt of the board away from facing the camera, degrees.
        max_roll_deg: largest rotation of the board about the viewing axis, degrees.
        max_tries_per_pose: give up after ``num_poses * max_tries_per_pose`` rendered
            configurations.
        min_views: fewest usable views to attempt a calibration, 5..num_poses; ``None`` =
            min(8, num_poses).
        max_homography_residual_px: a view is rejected when a detected corner is further
            than this from the best board-to-image homography (a detector slip), pixels of
            the calibration image.
        max_view_rms_factor: after a first calibration, views whose reprojection RMS exceeds
            this multiple of the median view's are dropped and the camera re-estimated.
        min_board_fraction: a view is occluded when less than this fraction of the
            board's image area (inside its outer corners) shows the board body.
        distortion: lens distortion to estimate: "none", "radial" (k1, k2) or "full".
        corner_method: "sb" (findChessboardCornersSB) or "subpix" (findChessboardCorners
            + cornerSubPix).
        hand_eye_method: cv2.calibrateHandEye method ("park", "tsai", "horaud",
            "andreff", "daniilidis").
        refine: refine the hand-eye result over every corner's reprojection error.
    """

    num_poses: int = field(default=25, metadata={"flag": "--poses"})
    seed: int = 0
    render_scale: int = 4
    board: Checkerboard = field(default_factory=Checkerboard)
    mount_body: str | None = None
    board_pos_m: tuple[float, float, float] = (0.0, 0.15, 0.0)
    board_quat_wxyz: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)
    view_qpos: tuple[float, ...] | None = None
    board_width_fraction: tuple[float, float] = (0.4, 0.65)
    max_tilt_deg: float = 35.0
    max_roll_deg: float = 30.0
    max_tries_per_pose: int = 6
    min_views: int | None = None
    max_homography_residual_px: float = 1.0
    max_view_rms_factor: float = 3.0
    min_board_fraction: float = 0.995
    distortion: str = field(default="radial", metadata={"choices": DISTORTION_MODELS})
    corner_method: str = field(default="subpix", metadata={"choices": ("sb", "subpix")})
    hand_eye_method: str = field(default="park", metadata={"choices": tuple(sorted(HAND_EYE_METHODS))})
    refine: bool = True

    def __post_init__(self) -> None:
        if not isinstance(self.num_poses, int) or self.num_poses < 5:
            raise InvalidConfig(f"calibration num_poses must be an integer >= 5, got {self.num_poses!r}")
        if not isinstance(self.render_scale, int) or not 1 <= self.render_scale <= 8:
            raise InvalidConfig(f"calibration render_scale must be an integer in 1..8, got {self.render_scale!r}")
        if not isinstance(self.board, Checkerboard):
            raise InvalidConfig(f"calibration board must be a Checkerboard, got {type(self.board).__name__}")
        if len(self.board_pos_m) != 3 or not all(math.isfinite(v) for v in self.board_pos_m):
            raise InvalidConfig(f"calibration board_pos_m must be 3 finite numbers, got {self.board_pos_m!r}")
        q = np.asarray(self.board_quat_wxyz, dtype=float)
        if q.shape != (4,) or not np.all(np.isfinite(q)) or np.linalg.norm(q) < 1e-9:
            raise InvalidConfig(f"calibration board_quat_wxyz must be a non-zero quaternion (w, x, y, z), got {self.board_quat_wxyz!r}")
        lo, hi = (float(v) for v in self.board_width_fraction)
        if not 0.05 <= lo <= hi <= 0.9:
            raise InvalidConfig(f"calibration board_width_fraction must be (min, max) with 0.05 <= min <= max <= 0.9, got {self.board_width_fraction!r}")
        if not 0.0 <= self.max_tilt_deg <= 60.0:
            raise InvalidConfig(f"calibration max_tilt_deg must be in [0, 60], got {self.max_tilt_deg!r}")
        if not 0.0 <= self.max_roll_deg <= 90.0:
            raise InvalidConfig(f"calibration max_roll_deg must be in [0, 90], got {self.max_roll_deg!r}")
        if not isinstance(self.max_tries_per_pose, int) or self.max_tries_per_pose < 1:
            raise InvalidConfig(f"calibration max_tries_per_pose must be an integer >= 1, got {self.max_tries_per_pose!r}")
        if self.min_views is None:
            object.__setattr__(self, "min_views", min(8, self.num_poses))
        if not isinstance(self.min_views, int) or not 5 <= self.min_views <= self.num_poses:
            raise InvalidConfig(f"calibration min_views must be an integer in 5..num_poses ({self.num_poses}), got {self.min_views!r}")
        if not self.max_homography_residual_px > 0:
            raise InvalidConfig(f"calibration max_homography_residual_px must be > 0, got {self.max_homography_residual_px!r}")
        if not self.max_view_rms_factor > 1:
            raise InvalidConfig(f"calibration max_view_rms_factor must be > 1, got {self.max_view_rms_factor!r}")
        if not 0.0 < self.min_board_fraction <= 1.0:
            raise InvalidConfig(f"calibration min_board_fraction must be in (0, 1], got {self.min_board_fraction!r}")
        if self.distortion not in DISTORTION_MODELS:
            raise InvalidConfig(f"calibration distortion must be one of {DISTORTION_MODELS}, got {self.distortion!r}")
        if self.corner_method not in ("sb", "subpix"):
            raise InvalidConfig(f"calibration corner_method must be 'sb' or 'subpix', got {self.corner_method!r}")
        if self.hand_eye_method not in HAND_EYE_METHODS:
            raise InvalidConfig(f"calibration hand_eye_method must be one of {sorted(HAND_EYE_METHODS)}, got {self.hand_eye_method!r}")
