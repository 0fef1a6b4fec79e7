"""The checkerboard that ``hsim calibrate`` mounts on the robot's gripper, and the scene compiled with it.

:func:`compile_with_board` loads a scene's MJCF as :func:`hsim.scene.load` does, adds the board
(:func:`add_board`) to the body :func:`mount_body` names, and compiles it; the board is visual only (no
contacts).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import mujoco

from hsim.tools.calibration_config import CalibrationConfig
from hsim.errors import CalibrationError, MalformedScene
from hsim.scene import Scene, load_spec
from perception.geometry.calibration import Checkerboard

BOARD_BODY = "hsim_calibration_board"
BOARD_MATERIALS = {"white": "hsim_calibration_white", "black": "hsim_calibration_black"}
BOARD_GEOM_GROUP = 1  # visible (group 0, collision, is hidden by the renderer)


def add_board(spec: mujoco.MjSpec, board: Checkerboard, mount_body: str, pos_m: tuple[float, float, float],
              quat_wxyz: tuple[float, float, float, float]) -> None:
    """Add a checkerboard body to an MJCF spec, fixed to ``mount_body``.

    The body ``BOARD_BODY``'s frame is the board frame of :class:`Checkerboard` shifted
    to the squares' centre: the printed face is its z = 0 plane, facing -z. The squares
    are coplanar box tiles (no overlapping faces, so no depth fighting) on a white
    plate behind them; visual only (no contacts), geom group ``BOARD_GEOM_GROUP``.
    """
    parent = spec.body(mount_body)
    if parent is None:
        raise CalibrationError(f"the scene has no body {mount_body!r} to mount the calibration board on; set CalibrationConfig.mount_body")
    spec.add_material(name=BOARD_MATERIALS["white"], rgba=[1, 1, 1, 1], specular=0.0, shininess=0.0, reflectance=0.0)
    spec.add_material(name=BOARD_MATERIALS["black"], rgba=[0, 0, 0, 1], specular=0.0, shininess=0.0, reflectance=0.0)
    body = parent.add_body(name=BOARD_BODY, pos=list(pos_m), quat=list(quat_wxyz))
    c = board.centre_m()
    tile_half_m = 0.00025
    plate_half_m = 0.001
    x0, y0, x1, y1 = board.plate_rect_m()
    common: dict[str, Any] = {"type": mujoco.mjtGeom.mjGEOM_BOX, "contype": 0, "conaffinity": 0, "group": BOARD_GEOM_GROUP,
                              "mass": 1e-3}
    body.add_geom(name=f"{BOARD_BODY}_plate", size=[(x1 - x0) / 2, (y1 - y0) / 2, plate_half_m],
                  pos=[(x0 + x1) / 2 - c[0], (y0 + y1) / 2 - c[1], 2 * tile_half_m + plate_half_m],
                  material=BOARD_MATERIALS["white"], **common)
    nx, ny = board.squares
    for i in range(nx):
        for j in range(ny):
            a0, b0, a1, b1 = board.square_rect_m(i, j)
            body.add_geom(name=f"{BOARD_BODY}_sq{i}_{j}", size=[(a1 - a0) / 2, (b1 - b0) / 2, tile_half_m],
                          pos=[(a0 + a1) / 2 - c[0], (b0 + b1) / 2 - c[1], tile_half_m],
                          material=BOARD_MATERIALS["black" if board.is_black(i, j) else "white"], **common)


def mount_body(scene: Scene, config: CalibrationConfig) -> str:
    """The body the board is fixed to: the configured one, else the body holding the task's grip site."""
    if config.mount_body is not None:
        return config.mount_body
    m = scene.model
    return m.body(int(m.site_bodyid[scene.site_id(scene.task.robot.grip_site)])).name


def compile_with_board(scene: Scene, config: CalibrationConfig) -> mujoco.MjModel:
    """Compile a scene's MJCF as :func:`hsim.scene.load` does, with the board added.

    The spec's mesh and texture folders are robosuite's assets, as in ``hsim.scene``.
    """
    path = Path(scene.path)
    try:
        spec = load_spec(path)
    except MalformedScene as exc:
        raise CalibrationError(str(exc)) from None
    add_board(spec, config.board, mount_body(scene, config), config.board_pos_m, config.board_quat_wxyz)
    try:
        return spec.compile()
    except ValueError as exc:
        raise CalibrationError(f"{path}: cannot compile with the calibration board: {str(exc).strip().splitlines()[0]}") from None
