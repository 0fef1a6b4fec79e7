"""The camera model the loop uses: a calibration file if the user gives one, else the scene's own camera."""

from __future__ import annotations

from pathlib import Path

import mujoco

from hsim.errors import CalibrationError
from hsim.scene import Scene
from perception.geometry.camera import CameraModel, CameraModelError


def perception_camera(scene: Scene, data: mujoco.MjData, calibration: Path | None = None) -> CameraModel:
    """The camera model downstream code uses: a calibration file if given, else the scene's own."""
    if calibration is None:
        return scene.camera_model(data)
    try:
        cam = CameraModel.load(calibration)
    except CameraModelError as exc:
        raise CalibrationError(str(exc)) from None
    t = scene.task.camera
    if (cam.width_px, cam.height_px) != (t.width, t.height):
        raise CalibrationError(
            f"{calibration}: calibration is for {cam.width_px}x{cam.height_px} images but the task's camera "
            f"renders {t.width}x{t.height}; recalibrate with hsim calibrate"
        )
    return cam
