"""The Transporter pick net behind the perception interface: the closed-loop baseline.

Transporter Networks' pick net answers one pixel per channel and has no
class head, so by itself it cannot say which sub-task comes next, and one
pixel gives no grasp yaw. The baseline therefore gets exactly what it
lacks, from the robot's own record and no simulator state:

* the sub-task is the first one of the task's order that the robot has not
  done: the caller passes that rule in as ``next_step(held_object,
  placed_objects)`` (hsim's :func:`hsim.rules.order.next_subtask` on the
  robot's record: holding an object means placing it; else the next object
  not yet placed is picked; all placed is done);
* its network has three *role* channels (``TRANSPORTER_NUM_ROLES`` in
  :mod:`perception.networks.baselines`; each primitive declares its keypoints' roles): the pick point (nut handle), the nut centre
  (the handle-to-centre direction is the grasp yaw) and the place point (peg
  top). Transporter Networks pick with one network and place with another;
  here they are channels of one hourglass. A role is not an object: which nut
  or peg a channel points at is still the network's choice from the image,
  which is what the thesis finds the Transporter's pick net bad at.

Role pixels become the chosen sub-task's keypoints in the decision; the
others are unknown (NaN). A role channel whose read-out window holds little
softmax mass makes its keypoint unknown, so the runner looks again.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F

from perception.learning.device import resolve_device
from perception.policies.policy import DONE, Decision, KeypointGeometry, Observation
from perception.networks.sea_net import argmax_uv
from perception.policies.sea_net_policy import PolicyConfig, ViewedInput
from perception.geometry.views import ViewSpec


@dataclass(frozen=True)
class SubtaskStep:
    """One sub-task as the baseline sees it: name, keypoint indices and the role channel that answers each."""

    name: str
    keypoints: tuple[int, ...]
    roles: tuple[int, ...] = ()


NextStep = Callable[[str | None, tuple[str, ...]], int | None]


class TransporterPolicy:
    """A trained Transporter pick net (role channels) following the task's order.

    Args:
        model: :class:`perception.networks.baselines.TransporterPickNet` with one channel per role (eval mode).
        steps: the task's sub-tasks in order, each with its keypoints' roles.
        next_step: the task's order: (held object, placed objects) -> index of the next
            step, or None when all are done.
        image_hw: (H, W) of the camera's frames.
        view: what the network looks at (default: the camera's RGB image).
        geometry: the task's K keypoints (:class:`~perception.policies.policy.KeypointGeometry`: their planes; the
            decision's keypoint array has K rows).
    """

    name = "transporter"
    needs_segmentation = False

    def __init__(self, model: torch.nn.Module, steps: list[SubtaskStep], next_step: NextStep,
                 geometry: KeypointGeometry, image_hw: tuple[int, int], config: PolicyConfig = PolicyConfig(),
                 checkpoint_path: str | None = None, view: ViewSpec | None = None) -> None:
        for st in steps:
            if len(st.roles) != len(st.keypoints) or max(st.roles, default=-1) >= model.config.channels:
                raise ValueError(f"sub-task {st.name} needs roles {st.roles} for its {len(st.keypoints)} keypoints "
                                 f"but the network has {model.config.channels} channels")
        self.device = resolve_device(config.device)
        self.model = model.eval().to(self.device, memory_format=torch.channels_last)  # faster convolutions, as SEA Net's policy
        self.steps = list(steps)
        self.next_step = next_step
        self.num_keypoints = len(geometry.plane_z_m)
        self.image_hw = tuple(image_hw)
        self.config = config
        self.checkpoint_path = checkpoint_path
        self.view = view or ViewSpec()
        self.keypoint_plane_z_m = np.asarray(geometry.plane_z_m, dtype=np.float64)
        torch.set_num_threads(config.num_threads)

    @torch.no_grad()
    def decide(self, observation: Observation) -> Decision:
        inp = ViewedInput(self.view, observation, self.image_hw)
        uv_all = np.full((self.num_keypoints, 2), np.nan)
        mass_all = np.zeros(self.num_keypoints)
        c = self.next_step(observation.held_object, tuple(observation.placed_objects))
        if c is None:
            return Decision(subtask=None, subtask_name=DONE, keypoints_uv=uv_all, keypoint_confidence=mass_all,
                            confidence=1.0)
        logits = self.model(inp.tensor.to(self.device)).cpu()
        uv, mass = argmax_uv(logits, self.model.config.subpixel_radius)
        uv, mass = uv[0].numpy().astype(np.float64), mass[0].numpy().astype(np.float64)
        step = self.steps[c]
        for kp, r in zip(step.keypoints, step.roles):
            mass_all[kp] = mass[r]
            if mass[r] >= self.config.min_keypoint_mass:
                uv_all[kp] = uv[r]
        uv_all, world = inp.decision_points(uv_all, self.keypoint_plane_z_m)
        heatmap = None
        if inp.heatmap_is_on_the_frame:
            heatmap = F.softmax(logits[0, step.roles[0]].reshape(-1).float(), 0).reshape(logits.shape[-2:]).numpy()
        # no class head: the order, not the network, chose the sub-task, so the decision is as sure as the order
        return Decision(subtask=c, subtask_name=self.steps[c].name, keypoints_uv=uv_all,
                        keypoint_confidence=mass_all, confidence=1.0, heatmap=heatmap, keypoints_world_m=world)
