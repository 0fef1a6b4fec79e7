"""SEA Net behind the perception interface: one frame in, one decision out.

The classification head picks the next sub-task (or done); every keypoint
channel's image-wide softmax gives that keypoint's pixel (soft-argmax around
the peak). The decision's confidence is the class probability; a keypoint
channel whose peak window holds little probability mass marks its keypoint
as unknown (NaN), so the loop looks again instead of acting on it.

The network sees its :class:`~perception.views.ViewSpec` (the camera image, as
in the thesis, or a calibrated heightmap). A heightmap pixel already is a
calibrated world point (the heightmap was built by back-projecting every depth
pixel): the decision carries those points (``keypoints_world_m``) beside their
camera pixels, and the loop uses them instead of back-projecting the pixels
again, which would lose a thin peg's top to the table behind it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F

from perception.policy import DONE, Decision, Observation
from perception.sea_net import SeaNet, argmax_uv
from perception.training import _to_tensor
from perception.views import ViewSpec, render_view, view_to_world


class ViewedInput:
    """A network's input for one observation, in its view, and the way from view pixels back.

    Both learned policies read frames through this: the camera's RGB (the thesis, the frame as
    it is), or a view (:mod:`perception.views`) whose pixels are mapped to calibrated world
    points and their camera pixels.
    """

    def __init__(self, view: ViewSpec, observation: Observation, image_hw: tuple[int, int]) -> None:
        rgb = observation.rgb
        if rgb.shape[:2] != tuple(image_hw):
            raise ValueError(f"frame is {rgb.shape[:2]} but the network was trained on {tuple(image_hw)} images")
        self.spec, self.observation = view, observation
        self.view = None if view.is_camera_rgb else render_view(view, rgb, observation.depth_m, observation.camera)
        self.tensor = _to_tensor((rgb if self.view is None else self.view.image)[None], True)

    def decision_points(self, uv_view: np.ndarray, plane_z_m: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        """(camera pixels (K, 2), world points (K, 3) or None) of view pixels (K, 2); NaN stays NaN."""
        if self.view is None:
            return uv_view, None
        world = view_to_world(self.spec, uv_view, self.view, self.observation.camera, plane_z_m)
        return self.observation.camera.project(world)[0], world

    @property
    def heatmap_is_on_the_frame(self) -> bool:
        """Whether the network's maps lie on the camera frame (an overlay can show them)."""
        return self.spec.kind == "camera"


@dataclass(frozen=True)
class PolicyConfig:
    """Attributes:
        min_keypoint_mass: a needed keypoint whose read-out window holds less
            softmax mass than this is reported as unknown.
        num_threads: torch threads for inference.
    """

    min_keypoint_mass: float = 0.05
    num_threads: int = 2

    def __post_init__(self) -> None:
        if not 0.0 <= self.min_keypoint_mass <= 1.0:
            raise ValueError(f"min_keypoint_mass must be in [0, 1], got {self.min_keypoint_mass}")


class SeaNetPolicy:
    """A trained SEA Net deciding sub-tasks and keypoint pixels.

    Args:
        model: the network (eval mode).
        subtask_names: the task's sub-tasks, class order (class S is done).
        subtask_keypoints: keypoint indices each sub-task uses.
        image_hw: (H, W) of the camera's frames.
        view: what the network looks at (default: the camera's RGB image).
        keypoint_plane_z_m: (K,) world z of the plane a keypoint lies on where it has no surface
            of its own (NaN elsewhere); a heightmap view places such keypoints on it.
    """

    name = "seanet"
    needs_segmentation = False

    def __init__(self, model: SeaNet, subtask_names: list[str], subtask_keypoints: list[list[int]],
                 image_hw: tuple[int, int], config: PolicyConfig = PolicyConfig(),
                 checkpoint_path: str | None = None, view: ViewSpec | None = None,
                 keypoint_plane_z_m: np.ndarray | None = None) -> None:
        # channels-last lets oneDNN run the convolutions about 1.5x faster on this CPU (benchmarks/seanet_latency.py)
        self.model = model.eval().to(memory_format=torch.channels_last)
        self.subtask_names = list(subtask_names)
        self.subtask_keypoints = [list(k) for k in subtask_keypoints]
        self.image_hw = tuple(image_hw)
        self.config = config
        self.checkpoint_path = checkpoint_path
        self.view = view or ViewSpec()
        k = model.config.num_keypoints
        self.keypoint_plane_z_m = (np.full(k, np.nan) if keypoint_plane_z_m is None
                                   else np.asarray(keypoint_plane_z_m, dtype=np.float64))
        torch.set_num_threads(config.num_threads)

    @torch.no_grad()
    def decide(self, observation: Observation) -> Decision:
        inp = ViewedInput(self.view, observation, self.image_hw)
        logits, class_logits = self.model(inp.tensor)
        n_cls = len(self.subtask_names) + 1
        probs = F.softmax(class_logits[0, :n_cls].float(), -1).numpy()
        uv, mass = argmax_uv(logits, self.model.config.subpixel_radius)
        uv, mass = uv[0].numpy().astype(np.float64), mass[0].numpy().astype(np.float64)
        c = int(probs.argmax())
        known = mass >= self.config.min_keypoint_mass
        uv, world = inp.decision_points(np.where(known[:, None], uv, np.nan), self.keypoint_plane_z_m)
        if c == len(self.subtask_names):
            return Decision(subtask=None, subtask_name=DONE, keypoints_uv=uv, keypoint_confidence=mass,
                            confidence=float(probs[c]), class_probs=probs, keypoints_world_m=world)
        channel = self.subtask_keypoints[c][0]
        heatmap = None  # an overlay on the camera image: only a camera view's heatmap lies on it
        if inp.heatmap_is_on_the_frame:
            heatmap = F.softmax(logits[0, channel].reshape(-1).float(), 0).reshape(logits.shape[-2:]).numpy()
        return Decision(subtask=c, subtask_name=self.subtask_names[c], keypoints_uv=uv, keypoint_confidence=mass,
                        confidence=float(probs[c]), class_probs=probs, heatmap=heatmap, keypoints_world_m=world)
