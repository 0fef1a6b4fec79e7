"""Regenerate the scene MJCF files from robosuite's own environments.

Run from the repository root:  python scenes/make_scenes.py

robosuite builds its task models in Python; this script asks robosuite for the
compiled MJCF of its NutAssembly (and PickPlaceCan, PickPlaceBread, Stack) task with a Panda arm and
writes it with every asset path made relative to robosuite's
``models/assets`` folder, so the files carry no absolute paths.
``hsim.scene.load`` points MuJoCo's ``meshdir``/``texturedir`` at the installed
robosuite package when it compiles the file. Body, site, joint and actuator
names are robosuite's, unchanged, so robosuite's own success rule applies.

One element is added: the perception camera ``hsim_perception`` (see the
README for why it is placed where it is). The wide-reset nut assembly scenes
(``nut_assembly_d1.xml``, ``nut_assembly_d2.xml``) are robosuite's NutAssembly
model with a wider perception camera; their task files move the pegs. MimicGen's
Square (``square_d0.xml`` .. ``square_d2.xml``) is robosuite's NutAssemblySquare:
one square nut (robosuite parks the round one); at D1 and D2 the round peg is
moved off the table too, as MimicGen does.
"""

from __future__ import annotations

import os
import re
import sys
from pathlib import Path

import numpy as np

os.environ.setdefault("MUJOCO_GL", "egl")

SCENES_DIR = Path(__file__).resolve().parent

# Camera looking at the table from the front, steeper than robosuite's
# agentview so that the pegs hide less of the nuts and the arm, which comes
# from -x, stays out of the frame when it is parked.
PERCEPTION_CAMERA = (
    '<camera name="hsim_perception" mode="targetbody" target="hsim_perception_target" '
    'pos="0.42 0 1.52" fovy="44"/>'
)
PERCEPTION_TARGET = '<body name="hsim_perception_target" pos="0.03 0 0.82"/>'

# The wide-reset tasks (D1, D2) place nuts and pegs anywhere in x, y in [-0.25, 0.25]: a camera further
# out and higher, on the same side, that sees the whole square with the nuts' handles (README, "Nut
# assembly across the table").
WIDE_CAMERA = (
    '<camera name="hsim_perception" mode="targetbody" target="hsim_perception_target" '
    'pos="0.45 0 2.0" fovy="32"/>'
)
WIDE_TARGET = '<body name="hsim_perception_target" pos="-0.02 0 0.82"/>'

# PickPlaceCan: the can starts in bin1 (x -0.02..0.22, y -0.42..-0.08) and goes to the near quadrant of bin2
# (x 0.10..0.295, y 0.28..0.525); a camera opposite the robot, high enough to see both (README, "More tasks").
CAN_CAMERA = (
    '<camera name="hsim_perception" mode="targetbody" target="hsim_perception_target" '
    'pos="0.6 -0.03 1.9" fovy="50"/>'
)
CAN_TARGET = '<body name="hsim_perception_target" pos="0.1 -0.03 0.82"/>'

# PickPlaceBread: the bread starts in bin1 as the can does and goes to bin2's quadrant nearer the table's centre
# line (x 0.10..0.295, y 0.035..0.28): the can's camera sees both bins, so the bread's scene uses it unchanged.

# Stack: both cubes start within x, y in [-0.08, 0.08] of the table's centre, on its top at 0.80; a camera in
# front of the table like nut assembly's, a little closer, so that a 4 cm cube spans ~14 pixels (README,
# "More tasks").
STACK_CAMERA = (
    '<camera name="hsim_perception" mode="targetbody" target="hsim_perception_target" '
    'pos="0.4 0 1.45" fovy="36"/>'
)
STACK_TARGET = '<body name="hsim_perception_target" pos="0 0 0.8"/>'

# robosuite environment, file written, (target body, camera)
SCENES = (
    ("NutAssembly", "nut_assembly.xml", (PERCEPTION_TARGET, PERCEPTION_CAMERA)),
    ("PickPlaceCan", "pick_place_can.xml", (CAN_TARGET, CAN_CAMERA)),
    ("PickPlaceBread", "pick_place_bread.xml", (CAN_TARGET, CAN_CAMERA)),
    ("Stack", "stack.xml", (STACK_TARGET, STACK_CAMERA)),
    ("NutAssembly", "nut_assembly_d1.xml", (WIDE_TARGET, WIDE_CAMERA)),
    ("NutAssembly", "nut_assembly_d2.xml", (WIDE_TARGET, WIDE_CAMERA)),
    ("NutAssemblySquare", "square_d0.xml", (PERCEPTION_TARGET, PERCEPTION_CAMERA)),
    ("NutAssemblySquare", "square_d1.xml", (WIDE_TARGET, WIDE_CAMERA)),
    ("NutAssemblySquare", "square_d2.xml", (WIDE_TARGET, WIDE_CAMERA)),
)

#: Per file, the fixed bodies moved out of the scene: MimicGen's Square D1 and D2 put the round peg at x = -10
#: (robosuite parks the round nut itself, as for every NutAssemblySquare reset).
OFF_THE_TABLE = {"square_d1.xml": ("peg2",), "square_d2.xml": ("peg2",)}

#: Per robosuite env, the visual-only marker bodies parked at (10, 10, 10) (see _robosuite_xml).
_PICK_PLACE_MARKERS = ("VisualMilk_main", "VisualBread_main", "VisualCereal_main", "VisualCan_main")
MARKER_BODIES = {"PickPlaceCan": _PICK_PLACE_MARKERS, "PickPlaceBread": _PICK_PLACE_MARKERS}


def _set_body_pos(xml: str, name: str, pos: str) -> str:
    """``xml`` with body ``name``'s ``pos`` attribute set to ``pos`` (added where it has none); refuses a name
    whose body element is not found exactly once."""
    element = re.compile(rf'<body name="{re.escape(name)}"( pos="[^"]*")?')
    xml, n = element.subn(f'<body name="{name}" pos="{pos}"', xml)
    if n != 1:
        raise SystemExit(f"cannot move {name}: its body element was not found once")
    return xml


def _robosuite_xml(env_name: str) -> str:
    import robosuite

    env = robosuite.make(
        env_name,
        robots="Panda",
        has_renderer=False,
        has_offscreen_renderer=False,
        use_camera_obs=False,
        control_freq=20,
    )
    env.reset()
    xml = env.sim.model.get_xml()
    # Objects robosuite parks out of the scene at reset (PickPlaceCan's milk, bread and cereal at (10, 10, 10),
    # through their free joints' qpos) start there in the file too: a free body starts at its body pos.
    model, data = env.sim.model, env.sim.data
    for j in range(model.njnt):
        body = model.jnt_bodyid[j]
        if model.jnt_type[j] == 0 and float(np.linalg.norm(data.body_xpos[body])) > 5.0:
            xml = _set_body_pos(xml, model.body_id2name(body), " ".join(f"{v:g}" for v in data.body_xpos[body]))
    # robosuite's marker bodies, visual only (no joint, no collision, no mass), that show in bin2 where each
    # object goes: robosuite 1.5.1 leaves all four there after reset. They are parked with the unused objects,
    # so that the camera sees one can, not the real one and a translucent ghost in the quadrant.
    for name in MARKER_BODIES.get(env_name, ()):
        xml = _set_body_pos(xml, name, "10 10 10")
    env.close()
    return xml


def _portable(xml: str) -> str:
    import robosuite

    assets = os.path.join(os.path.dirname(robosuite.__file__), "models", "assets") + os.sep
    xml = xml.replace(assets, "")
    xml = re.sub(r'<compiler ([^>]*)meshdir="[^"]*"', r"<compiler \1", xml)
    if re.search(r'file="/', xml):
        bad = re.search(r'file="(/[^"]+)"', xml).group(1)
        raise SystemExit(f"absolute asset path left in the scene: {bad}")
    return xml


def _add_camera(xml: str, target: str, camera: str) -> str:
    # The camera goes right after robosuite's agentview camera in worldbody.
    anchor = re.search(r'<camera name="agentview"[^>]*/>', xml)
    if anchor is None:
        raise SystemExit("robosuite's agentview camera not found: cannot place the perception camera")
    return xml[: anchor.end()] + "\n    " + target + "\n    " + camera + xml[anchor.end() :]


def _move_off_the_table(xml: str, bodies: tuple[str, ...]) -> str:
    """``xml`` with each of ``bodies`` at x = -10, y = 0, its height kept."""
    for name in bodies:
        pos = re.search(rf'<body name="{re.escape(name)}" pos="([^"]*)"', xml)
        if pos is None:
            raise SystemExit(f"cannot move {name} off the table: it has no body element with a pos")
        xml = _set_body_pos(xml, name, f"-10 0 {pos.group(1).split()[2]}")
    return xml


def main() -> int:
    only = set(sys.argv[1:])  # e.g. pick_place_can.xml: regenerate only the files named
    compiled: dict[str, str] = {}
    for env_name, out_name, (target, camera) in SCENES:
        if only and out_name not in only:
            continue
        if env_name not in compiled:
            compiled[env_name] = _portable(_robosuite_xml(env_name))
        xml = _move_off_the_table(_add_camera(compiled[env_name], target, camera), OFF_THE_TABLE.get(out_name, ()))
        header = (
            f"<!-- robosuite {env_name} (Panda), generated by scenes/make_scenes.py. Asset paths are relative\n"
            "     to robosuite's models/assets folder; hsim.scene.load resolves them. -->\n"
        )
        (SCENES_DIR / out_name).write_text(header + xml)
        print(f"wrote {SCENES_DIR / out_name}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
