"""hsim's own log messages: one dataclass per JSON topic, the one definition of each.

The writer (:mod:`hsim.log.writer`) logs these dataclasses, registers each
topic's channel with :func:`hsim.schema.json_schema` of its dataclass (so
Foxglove and any MCAP tool see the schema), and the reader
(:mod:`hsim.log.reader`) returns the same dataclasses. The Foxglove topics
(images, calibration, ``/tf``, ``/joint_states``) use Foxglove's own protobuf
schemas instead.

=====================  =======================  =====================================================
topic                  message                  when
=====================  =======================  =====================================================
``/hsim/decision``     :class:`DecisionMessage`  every perception decision
``/hsim/event``        :class:`EventMessage`     primitive start/end, grasp, look again, expert phase
``/hsim/label``        :class:`LabelMessage`     every demonstration frame (``hsim collect``)
``/hsim/wrist``        :class:`WristMessage`     with every ``/joint_states`` (robots with a wrist sensor)
``/hsim/episode``      :class:`EpisodeMessage`   the outcome; always the file's last message
=====================  =======================  =====================================================
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum
from typing import Any, ClassVar

from hsim.failures import FailureKind

TOPIC_DECISION = "/hsim/decision"
TOPIC_EVENT = "/hsim/event"
TOPIC_EPISODE = "/hsim/episode"
TOPIC_LABEL = "/hsim/label"
TOPIC_WRIST = "/hsim/wrist"
EPISODE_SCHEMA_VERSION = 2

#: a point or pixel whose coordinates may be unknown (null stands for NaN)
Coords = list[float | None]


@dataclass(frozen=True)
class DecisionMessage:
    """One perception decision: which sub-task comes next and where (pixels and world).

    Attributes:
        sub_task: name of the chosen sub-task, or "done".
        sub_task_index: index of the chosen sub-task; null when done.
        camera: camera whose frame was used.
        labels: names of the chosen sub-task's keypoints.
        pixels_uv: one (u, v) pixel per label (u right, v down; OpenCV convention); null where unknown.
        all_pixels_uv: every task keypoint's pixel by name.
        confidence: the decision's confidence in [0, 1].
        class_probs: probabilities over sub-tasks and done, when the policy has a class head.
        target_world_m: each label's back-projected 3D point, world frame, metres (null where invalid).
    """

    SCHEMA_NAME: ClassVar[str] = "hsim.Decision"

    sub_task: str
    sub_task_index: int | None
    camera: str
    labels: list[str]
    pixels_uv: list[Coords]
    all_pixels_uv: dict[str, Coords]
    confidence: float
    class_probs: list[float] | None
    target_world_m: dict[str, Coords]


class EventKind(str, Enum):
    """What an ``/hsim/event`` reports."""

    PRIMITIVE_START = "primitive_start"
    PRIMITIVE_END = "primitive_end"
    GRASP = "grasp"
    LOOK_AGAIN = "look_again"
    EXPERT_PHASE = "expert_phase"
    FRAME_DROPPED = "frame_dropped"
    PUSH = "push"
    HELD_CHECK = "held_check"


@dataclass(frozen=True)
class EventMessage:
    """A discrete event of the loop.

    Attributes:
        kind: what happened.
        primitive: the primitive (primitive_start / primitive_end).
        object: the object (grasp).
        success: the result (primitive_end, grasp).
        reason: why it failed, if it did (primitive_end, grasp), or why the loop looks again (look_again).
        target_world_m: the primitive's target, world frame, metres (primitive_start).
        sim_s: simulated duration, seconds (primitive_end).
        wall_s: wall time, seconds (primitive_end).
        confidence: the decision's confidence (look_again).
        phase: the expert's sub-task count so far (expert_phase; demonstrations' self-check).
        lean_deg: the hand's lean out along the handle, degrees (grasp; 0: straight down).
        opening_mm: the fingers' opening after closing, mm (grasp), from their encoders.
        wrist_load_N: how much the wrist sensor's force changed from before the close to after the lift, N
            (grasp).
        held: held_check only: the object the camera sees in the hand after a pick (None: none seen there).

    ``held_check`` is the look after a pick (:mod:`hsim.loop.held`): ``object`` the one the robot meant to
    pick, ``held`` the one the camera places in its hand, ``success`` whether they agree.

    A fault of ``hsim run --faults`` (:mod:`hsim.world.faults`) reports itself too: ``frame_dropped`` (a camera frame
    that did not arrive) and ``push`` (its ``object`` and ``reason``, the impulse).
    """

    SCHEMA_NAME: ClassVar[str] = "hsim.Event"

    kind: EventKind
    primitive: str | None = None
    object: str | None = None
    success: bool | None = None
    reason: str | None = None
    target_world_m: Coords | None = None
    sim_s: float | None = None
    wall_s: float | None = None
    confidence: float | None = None
    phase: int | None = None
    lean_deg: float | None = None
    opening_mm: float | None = None
    wrist_load_N: float | None = None
    held: str | None = None


@dataclass(frozen=True)
class WristMessage:
    """The wrist force-torque sensor: what it reads, and the wrench the world puts on the hand.

    Attributes:
        site: the sensor's site (robosuite's ``gripper0_right_ft_frame``).
        force_N / torque_Nm: the sensor's reading, in its site's frame (the hand's own weight included).
        external_force_world_N: the reading less the hand's weight (from the model, at the encoders' pose), in
            the world frame: what contact pushes on the hand with (``controllers.impedance.WristWrench``).
        external_torque_site_Nm: the same for the torque, about the sensor's site, in its frame.
    """

    SCHEMA_NAME: ClassVar[str] = "hsim.Wrist"

    site: str
    force_N: list[float]
    torque_Nm: list[float]
    external_force_world_N: list[float]
    external_torque_site_Nm: list[float]


@dataclass(frozen=True)
class LabelMessage:
    """Ground truth logged with a demonstration frame (same timestamp as its image), from which training labels are made.

    Attributes:
        camera: the camera of the frame.
        keypoint_names: the task's keypoints, in order.
        keypoints_world_m: each keypoint's world position, metres.
        visible: whether the rendered segmentation shows each keypoint's body at its pixel.
        gripper_closed: the gripper actuation command at this frame.
    """

    SCHEMA_NAME: ClassVar[str] = "hsim.Label"

    camera: str
    keypoint_names: list[str]
    keypoints_world_m: list[list[float]]
    visible: list[bool]
    gripper_closed: bool


@dataclass(frozen=True)
class EpisodeMessage:
    """The episode's outcome; always the last message of the file.

    Attributes:
        success: whether the task's success rule held at the end.
        failure: null, or why the episode failed (for people).
        failure_kind: null, or the failure's kind (hsim.failures.FailureKind).
        interrupted: true if Ctrl-C, SIGTERM or an error ended the episode early.
        seed: the episode's seed.
        scene: the scene file.
        perception: the perception policy's name.
        checkpoint: the checkpoint the policy loaded, if any.
        sim_s: last simulation time logged, seconds.
        wall_s: wall time from opening the log to closing it, seconds.
        versions: versions of the packages that shape an episode.
        message_counts: messages per topic.
        schema_version: version of this message's layout.
        stats: the episode's figures (decisions, IK and tracking, latency), as in summary.json.
        appearance: the scene randomisation drawn for the episode (light, surfaces, camera, clutter,
            layout), or null when the scene was not randomised.
    """

    SCHEMA_NAME: ClassVar[str] = "hsim.Episode"

    success: bool
    failure: str | None
    failure_kind: FailureKind | None
    interrupted: bool
    seed: int
    scene: str
    perception: str
    checkpoint: str | None
    sim_s: float
    wall_s: float
    versions: dict[str, str]
    message_counts: dict[str, int]
    schema_version: int = EPISODE_SCHEMA_VERSION
    stats: dict[str, Any] | None = None
    appearance: dict[str, Any] | None = None


#: topic -> the message dataclass logged on it (the writer's channels and the reader's decoders)
MESSAGE_OF_TOPIC: dict[str, type] = {
    TOPIC_DECISION: DecisionMessage,
    TOPIC_EVENT: EventMessage,
    TOPIC_LABEL: LabelMessage,
    TOPIC_WRIST: WristMessage,
    TOPIC_EPISODE: EpisodeMessage,
}
