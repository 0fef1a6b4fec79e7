"""A Foxglove layout for hsim's episode logs, built with foxglove-sdk's own :mod:`foxglove.layouts`.

``hsim inspect PATH --foxglove-layout FILE`` writes it (Foxglove: Layouts -> Import from file). Its panels:

- the perception camera with the decision's keypoints (``/camera/<cam>/keypoints``) and the 3D scene
  (``/hsim/scene``) projected through the calibration;
- the decision frame as the loop logged it (``/camera/<cam>/overlay``: the chosen keypoints, a heatmap);
- a 3D panel of ``/hsim/scene`` (table, pegs, back-projected targets, each primitive's planned path, the
  grasp pose) and the ``/tf`` frames, in the ``world`` frame;
- the decision timeline: ``/hsim/decision`` sub-task and ``/hsim/event`` kinds over time;
- the arm's joint positions from ``/joint_states``;
- the contact force on the hand from ``/hsim/wrist`` (the wrist sensor less the hand's weight, world frame);
- the episode's outcome (``/hsim/episode``).

:func:`layout_topics` lists every topic a layout references (tests check each is in a real log).
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import foxglove.layouts as fl

from hsim.log.messages import TOPIC_DECISION, TOPIC_EPISODE, TOPIC_EVENT, TOPIC_WRIST
from hsim.log.scene3d import TOPIC_SCENE
from hsim.log.writer import TOPIC_JOINT_STATES, WORLD_FRAME, camera_topic

#: layout JSON keys whose value is one topic; keys whose dict keys are topics; keys whose value is a FoxQL path
_TOPIC_KEYS = ("imageTopic", "calibrationTopic", "topic")
_TOPIC_DICT_KEYS = ("topics", "annotations")
_PATH_KEYS = ("value", "topicPath", "xValuePath", "timestampPath")


def episode_layout(camera: str, joint_names: Sequence[str], wrist: bool = True) -> fl.Layout:
    """The layout for logs of a task whose perception camera is ``camera``; plots ``joint_names`` (from
    ``/joint_states``) and, with ``wrist``, the contact force from ``/hsim/wrist``."""
    scene_settings = fl.BaseRendererSceneUpdateTopicSettings(visible=True)
    camera_panel = fl.ImagePanel(title=f"{camera}: keypoints and 3D scene", config=fl.ImageConfig(
        topics={TOPIC_SCENE: scene_settings},
        image_mode=fl.ImageModeConfig(
            image_topic=camera_topic(camera, "image"), calibration_topic=camera_topic(camera, "calibration"),
            annotations={camera_topic(camera, "keypoints"): fl.ImageAnnotationSettings(visible=True)})))
    overlay_panel = fl.ImagePanel(title="decision frame", config=fl.ImageConfig(
        image_mode=fl.ImageModeConfig(image_topic=camera_topic(camera, "overlay"))))
    three_d = fl.ThreeDeePanel(title="3D: targets, planned paths, grasp", config=fl.ThreeDeeConfig(
        follow_tf=WORLD_FRAME, fixed_frame=WORLD_FRAME, follow_mode="follow-none",
        topics={TOPIC_SCENE: scene_settings},
        layers={"grid": fl.BaseRendererGridLayerSettings(frame_id=WORLD_FRAME, size=2.0, divisions=20)},
        scene=fl.BaseRendererSceneSettings(transforms=fl.BaseRendererTransforms(show_label=True, axis_size=0.05)),
        camera_state=fl.ThreeDeeCameraState(distance=1.6, perspective=True, phi=55.0, theta_offset=180.0,
                                            target_offset=(0.0, 0.0, 0.85))))
    timeline = fl.StateTransitionsPanel(title="decision timeline", config=fl.StateTransitionsConfig(
        paths=[fl.StateTransitionsSeries(value=f"{TOPIC_DECISION}.sub_task", label="decision"),
               fl.StateTransitionsSeries(value=f"{TOPIC_EVENT}.kind", label="event"),
               fl.StateTransitionsSeries(value=f"{TOPIC_EVENT}.primitive", label="primitive")],
        show_points=True))
    joints = fl.PlotPanel(title="joint positions (rad, m)", config=fl.PlotConfig(
        paths=[fl.PlotSeries(value=f'{TOPIC_JOINT_STATES}.joints[:]{{name=="{name}"}}.position', label=name)
               for name in joint_names],
        show_legend=True))
    outcome = fl.RawMessagesPanel(title="outcome", config=fl.RawMessagesConfig(topic_path=TOPIC_EPISODE))
    plots = [fl.SplitItem(proportion=1, content=joints)]
    if wrist:
        forces = fl.PlotPanel(title="contact force on the hand (N, world)", config=fl.PlotConfig(
            paths=[fl.PlotSeries(value=f"{TOPIC_WRIST}.external_force_world_N[{i}]", label=f"F{axis}")
                   for i, axis in enumerate("xyz")],
            show_legend=True))
        plots.append(fl.SplitItem(proportion=1, content=forces))
    plot_column = fl.SplitContainer(direction="column", items=plots)
    left = fl.SplitContainer(direction="column", items=[fl.SplitItem(proportion=1, content=camera_panel),
                                                        fl.SplitItem(proportion=1, content=overlay_panel)])
    bottom = fl.SplitContainer(direction="row", items=[fl.SplitItem(proportion=1, content=timeline),
                                                       fl.SplitItem(proportion=1, content=plot_column),
                                                       fl.SplitItem(proportion=0.6, content=outcome)])
    right = fl.SplitContainer(direction="column", items=[fl.SplitItem(proportion=2, content=three_d),
                                                         fl.SplitItem(proportion=1, content=bottom)])
    return fl.Layout(content=fl.SplitContainer(direction="row", items=[fl.SplitItem(proportion=1, content=left),
                                                                        fl.SplitItem(proportion=2, content=right)]))


def _path_topic(path: str) -> str:
    """The topic of a FoxQL path: ``/joint_states.joints[:]...`` -> ``/joint_states``."""
    return path.split(".", 1)[0].split("{", 1)[0].split("[", 1)[0]


def layout_topics(layout: fl.Layout) -> set[str]:
    """Every topic the layout references (image, calibration, annotation, 3D and plotted topics)."""
    found: set[str] = set()

    def walk(node: Any) -> None:
        if isinstance(node, dict):
            for key, value in node.items():
                if key in _TOPIC_KEYS and isinstance(value, str):
                    found.add(value)
                elif key in _PATH_KEYS and isinstance(value, str) and value.startswith("/"):
                    found.add(_path_topic(value))
                elif key in _TOPIC_DICT_KEYS and isinstance(value, dict):
                    found.update(k for k in value if k.startswith("/"))
                walk(value)
        elif isinstance(node, list):
            for value in node:
                walk(value)

    walk(json.loads(layout.to_json()))
    return found


def layout_for_log(path: str | Path) -> fl.Layout:
    """The layout for an episode file (its camera and its logged joint names)."""
    from hsim.errors import McapReadError
    from hsim.log.reader import read_episode

    log = read_episode(path, decode_images=False, allow_truncated=True)
    cameras = sorted({t.split("/")[2] for t in log.topics if t.startswith("/camera/")})
    if not cameras:
        raise McapReadError(f"{path}: no camera topics: not an hsim episode log")
    names = list(log.joint_states[0].names) if log.joint_states else []
    return episode_layout(cameras[0], names, wrist=bool(log.wrist))


def write_layout(layout: fl.Layout, out: str | Path) -> Path:
    """Write the layout's JSON to ``out`` (atomically: a temporary file renamed into place)."""
    out = Path(out)
    tmp = out.with_name(out.name + ".tmp")
    tmp.write_text(json.dumps(json.loads(layout.to_json()), indent=2) + "\n")
    tmp.replace(out)
    return out
