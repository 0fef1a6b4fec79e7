"""SEA Net behind the perception interface: one frame in, one decision out.

The classification head picks the next sub-task (or done); every keypoint
channel's image-wide softmax gives that keypoint's pixel (soft-argmax around
the peak). The decision's confidence is the class probability; a keypoint
channel whose peak window holds little probability mass marks its keypoint
as unknown (NaN), so the loop looks again instead of acting on it.

The network sees its :class:`~perception.geometry.views.ViewSpec` (the camera image, as
in the thesis, or a calibrated heightmap). A heightmap pixel already is a
calibrated world point (the heightmap was built by back-projecting every depth
pixel): the decision carries those points (``keypoints_world_m``) beside their
camera pixels, and the loop uses them instead of back-projecting the pixels
again, which would lose a thin peg's top to the table behind it. There, too,
two keypoints of one rigid body are read out as a pair whose world distance is
the body's (:mod:`perception.geometry.rigid_keypoints`): a peak on an unrelated object
loses to the smaller peak that fits the nut.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F

from perception.learning.device import resolve_device
from perception.policies.policy import DONE, Decision, KeypointGeometry, Observation
from perception.geometry.fixture_fit import assign_tops, fit_top, merge_candidates
from perception.geometry.rigid_keypoints import (RigidPair, best_joint_read, distance_rules, linked_groups,
                                        peak_candidates)
from perception.networks.sea_net import SeaNet, argmax_uv
from perception.learning.training import _to_tensor
from perception.geometry.views import ViewSpec, render_view, view_to_world


class ViewedInput:
    """A network's input for one observation, in its view, and the way from view pixels back.

    Both learned policies read frames through this: the camera's RGB (the thesis, the frame as
    it is), or a view (:mod:`perception.geometry.views`) whose pixels are mapped to calibrated world
    points and their camera pixels.
    """

    def __init__(self, view: ViewSpec, observation: Observation, image_hw: tuple[int, int]) -> None:
        rgb = observation.rgb
        if view.kind == "camera" and rgb.shape[:2] != tuple(image_hw):  # (a heightmap's grid is in metres)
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


#: Fixture-top candidates closer than this are one (the two channels' peaks on one peg), metres.
MERGE_CANDIDATES_M = 0.015
#: A fixture's best face fit below this score (see :class:`perception.geometry.fixture_fit.TopFit`) is not trusted.
MIN_TOP_SCORE = 0.3


@dataclass(frozen=True)
class PolicyConfig:
    """Attributes:
        min_keypoint_mass: a needed keypoint whose read-out window holds less
            softmax mass than this is reported as unknown.
        num_threads: torch threads for inference.
        rigid_tolerance_m: read the keypoints that known distances link (two of one rigid body: the
            body's distance within this; two on different fixtures: at least the task's distance apart)
            together, as the strongest peaks that keep them (heightmap views,
            :func:`perception.geometry.rigid_keypoints.best_joint_read`); None: each channel's own peak, always.
        rigid_candidates: peaks per channel considered for a joint read-out.
        fixture_candidates: peaks per fixture-top channel where the fixtures' faces are fitted
            (0: no fit, the network's read-out as it is).
        device: where the network runs (auto, cpu, cuda; :func:`perception.learning.device.resolve_device`).
    """

    min_keypoint_mass: float = 0.05
    num_threads: int = 2
    rigid_tolerance_m: float | None = 0.015
    rigid_candidates: int = 4
    fixture_candidates: int = 2
    device: str = "cpu"

    def __post_init__(self) -> None:
        if not 0.0 <= self.min_keypoint_mass <= 1.0:
            raise ValueError(f"min_keypoint_mass must be in [0, 1], got {self.min_keypoint_mass}")
        if self.rigid_tolerance_m is not None and not self.rigid_tolerance_m > 0:
            raise ValueError(f"rigid_tolerance_m must be positive or None, got {self.rigid_tolerance_m}")
        if self.rigid_candidates < 1:
            raise ValueError(f"rigid_candidates must be >= 1, got {self.rigid_candidates}")


class SeaNetPolicy:
    """A trained SEA Net deciding sub-tasks and keypoint pixels.

    Args:
        model: the network (eval mode).
        subtask_names: the task's sub-tasks, class order (class S is done).
        subtask_keypoints: keypoint indices each sub-task uses.
        image_hw: (H, W) of the camera's frames.
        view: what the network looks at (default: the camera's RGB image).
        geometry: the keypoints' planes, rigid and apart pairs, fixture tops
            (:class:`~perception.policies.policy.KeypointGeometry`; None: nothing known). In a view with world points
            the pairs are read out together (see :class:`PolicyConfig`) and each fixture top is fitted to the
            depth image at its channels' peaks, the fixtures told apart by their shapes.
    """

    name = "seanet"
    needs_segmentation = False

    @property
    def needs_rgb(self) -> bool:
        """Only a view with colour reads the RGB image (a height-only heightmap reads the depth)."""
        return self.view.kind == "camera" or "rgb" in self.view.channels

    def __init__(self, model: SeaNet, subtask_names: list[str], subtask_keypoints: list[list[int]],
                 image_hw: tuple[int, int], config: PolicyConfig = PolicyConfig(),
                 checkpoint_path: str | None = None, view: ViewSpec | None = None,
                 geometry: KeypointGeometry | None = None) -> None:
        # channels-last lets oneDNN run the convolutions about 1.5x faster on this CPU (benchmarks/seanet_latency.py)
        self.device = resolve_device(config.device)
        self.model = model.eval().to(self.device, memory_format=torch.channels_last)
        self.subtask_names = list(subtask_names)
        self.subtask_keypoints = [list(k) for k in subtask_keypoints]
        self.image_hw = tuple(image_hw)
        self.config = config
        self.checkpoint_path = checkpoint_path
        self.view = view or ViewSpec()
        geometry = geometry or KeypointGeometry.unknown(model.config.num_keypoints)
        self.keypoint_plane_z_m = np.asarray(geometry.plane_z_m, dtype=np.float64)
        self.rigid_pairs = tuple(geometry.rigid_pairs)
        self.apart_pairs = tuple(geometry.apart_pairs)
        self.fixture_tops = tuple(geometry.fixture_tops)
        torch.set_num_threads(config.num_threads)

    @torch.no_grad()
    def decide(self, observation: Observation) -> Decision:
        inp = ViewedInput(self.view, observation, self.image_hw)
        grip = None
        if self.model.config.gripper_input:
            if observation.gripper_opening is None:
                raise ValueError("this SEA Net reads the gripper's opening, and the observation has none")
            grip = torch.tensor([observation.gripper_opening], dtype=torch.float32, device=self.device)
        logits, class_logits = self.model(inp.tensor.to(self.device), grip)
        logits, class_logits = logits.cpu(), class_logits.cpu()
        n_cls = len(self.subtask_names) + 1
        probs = F.softmax(class_logits[0, :n_cls].float(), -1).numpy()
        uv, mass = argmax_uv(logits, self.model.config.subpixel_radius)
        uv, mass = uv[0].numpy().astype(np.float64), mass[0].numpy().astype(np.float64)
        c = int(probs.argmax())
        known = mass >= self.config.min_keypoint_mass
        if inp.view is not None and self.config.rigid_tolerance_m is not None:
            for pair in self._read_linked(inp, logits[0], uv, mass):
                # the body's distance vouches for the weaker of a pair whose stronger peak is known
                known[[pair.a, pair.b]] = max(mass[pair.a], mass[pair.b]) >= self.config.min_keypoint_mass
        fixture_candidates = self._fixture_candidates(inp, logits[0]) if self.fixture_tops else None
        uv, world = inp.decision_points(np.where(known[:, None], uv, np.nan), self.keypoint_plane_z_m)
        if world is not None and fixture_candidates is not None:
            uv, world = self._fit_fixtures(inp, fixture_candidates, world)
        if c == len(self.subtask_names):
            return Decision(subtask=None, subtask_name=DONE, keypoints_uv=uv, keypoint_confidence=mass,
                            confidence=float(probs[c]), class_probs=probs, keypoints_world_m=world)
        channel = self.subtask_keypoints[c][0]
        heatmap = None  # an overlay on the camera image: only a camera view's heatmap lies on it
        if inp.heatmap_is_on_the_frame:
            heatmap = F.softmax(logits[0, channel].reshape(-1).float(), 0).reshape(logits.shape[-2:]).numpy()
        return Decision(subtask=c, subtask_name=self.subtask_names[c], keypoints_uv=uv, keypoint_confidence=mass,
                        confidence=float(probs[c]), class_probs=probs, heatmap=heatmap, keypoints_world_m=world)

    def _read_linked(self, inp: ViewedInput, logits: torch.Tensor, uv: np.ndarray, mass: np.ndarray
                     ) -> list[RigidPair]:
        """Overwrite ``uv`` and ``mass`` of each group of linked keypoints with the peaks
        :func:`~perception.geometry.rigid_keypoints.best_joint_read` chooses (a group no choice of which keeps a
        distance is left as it is); returns the rigid pairs the choices keep."""
        tol = self.config.rigid_tolerance_m
        rules = distance_rules(self.rigid_pairs, self.apart_pairs, tol)
        r = self.model.config.subpixel_radius or 0
        kept: list[RigidPair] = []
        for group in linked_groups(rules):
            local = {k: i for i, k in enumerate(group)}
            cands = []
            for k in group:
                prob = F.softmax(logits[k].reshape(-1).float(), 0).reshape(logits.shape[-2:]).numpy()
                c_uv, c_mass = peak_candidates(prob, self.config.rigid_candidates, r, suppress_px=2 * r + 1)
                world = inp.decision_points(c_uv, np.full(len(c_uv), self.keypoint_plane_z_m[k]))[1]
                cands.append((c_uv, c_mass, world))
            mine = [(local[a], local[b], lo, hi) for a, b, lo, hi in rules if a in local]
            choice = best_joint_read([c[2] for c in cands], [c[1] for c in cands], mine)
            if choice is None:
                continue
            for k, (c_uv, c_mass, _), i in zip(group, cands, choice):
                uv[k], mass[k] = c_uv[i], c_mass[i]
            for p in self.rigid_pairs:
                if p.a in local:
                    a, b = cands[local[p.a]][2][choice[local[p.a]]], cands[local[p.b]][2][choice[local[p.b]]]
                    if abs(float(np.linalg.norm(a - b)) - p.distance_m) <= tol:
                        kept.append(p)
        return kept

    def _fixture_candidates(self, inp: ViewedInput, logits: torch.Tensor) -> np.ndarray | None:
        """(N, 2) world x, y where the fixture-top channels peak (their two strongest peaks each, merged)."""
        if inp.view is None or self.config.fixture_candidates < 1:
            return None
        r = self.model.config.subpixel_radius or 0
        found = []
        for top in self.fixture_tops:
            prob = F.softmax(logits[top.center].reshape(-1).float(), 0).reshape(logits.shape[-2:]).numpy()
            c_uv, _ = peak_candidates(prob, self.config.fixture_candidates, r, suppress_px=2 * r + 1)
            found.append(inp.decision_points(c_uv, np.full(len(c_uv), top.shape.z_m))[1][:, :2])
        return merge_candidates(np.concatenate(found), MERGE_CANDIDATES_M)

    def _fit_fixtures(self, inp: ViewedInput, candidates_xy: np.ndarray, world: np.ndarray
                      ) -> tuple[np.ndarray, np.ndarray]:
        """The decision's (camera pixels, world points) with each fixture's face keypoints put where its
        shape fits the depth image best (a fixture none of whose fits scores :data:`MIN_TOP_SCORE` keeps
        the network's read-out)."""
        obs = inp.observation
        if len(candidates_xy) < len(self.fixture_tops):
            return obs.camera.project(world)[0], world
        fits = [[fit_top(obs.depth_m, obs.camera, np.r_[c, top.shape.z_m], top.shape) for c in candidates_xy]
                for top in self.fixture_tops]
        world = world.copy()
        for top, row, c in zip(self.fixture_tops, fits, assign_tops(fits)):
            fit = row[c]
            if fit.score < MIN_TOP_SCORE:
                continue
            centre = np.r_[fit.center_xy_m, top.shape.z_m]
            world[top.center] = centre
            period = top.shape.yaw_period_rad or 2.0 * np.pi
            for k, offset in top.on_face:
                # the copy of the point (the face's symmetric turns) nearest the network's own read-out
                turns = [fit.yaw_rad + n * period for n in range(int(round(2.0 * np.pi / period)))]
                copies = [centre + np.r_[np.cos(t) * offset[0] - np.sin(t) * offset[1],
                                         np.sin(t) * offset[0] + np.cos(t) * offset[1], 0.0] for t in turns]
                seen = world[k] if np.all(np.isfinite(world[k])) else centre
                world[k] = min(copies, key=lambda p: float(np.linalg.norm(p - seen)))
        return obs.camera.project(world)[0], world
