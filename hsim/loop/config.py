"""The settings of a run of closed-loop episodes (what ``hsim run`` and ``hsim collect`` fill)."""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

from hsim.errors import InvalidConfig
from hsim.world.faults import FAULTS, FaultSpec, fault_spec
from hsim.loop.ray_cluster import RayConfig
from hsim.policies.registry import POLICIES, policy_entry

if TYPE_CHECKING:
    from hsim.world.randomize import RandomizationSpec
    from hsim.scene import Scene


DEFAULT_OUT_DIR = Path("runs/latest")


def available_cpus() -> int:
    """The CPUs this process may run on."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


@dataclass(frozen=True)
class RunConfig:
    """A run of episodes.

    Attributes:
        scene: scene MJCF file, e.g. scenes/nut_assembly.xml.
        perception: the perception policy (see hsim.policies: seanet, oracle or transporter).
        episodes: number of episodes; episode i uses seed SEED+i.
        seed: first seed (default 10000: evaluation seeds never overlap the training seeds below 10000).
        out_dir: output folder for summary.json and the MCAP files (default runs/latest, which every run
            overwrites; a folder given here that holds another run's episodes is refused unless --resume
            or --overwrite; a folder another live run is writing to is always refused).
        workers: parallel worker processes (results identical to a serial run); at most one per episode
            and per CPU. A worker that dies has its episode run again once in a fresh worker, then recorded
            as worker_died.
        checkpoint: SEA Net or Transporter checkpoint (default: the SEA Net one shipped beside the scene).
        calibration: camera calibration file from hsim calibrate (default: the scene's own camera).
        log: write one MCAP file per episode.
        max_grasp_failures: missed grasps (retryable failures) tolerated per episode before giving up.
        max_looks: consecutive low-confidence (or invalid-depth) looks before giving up.
        min_confidence: decisions below this confidence make the loop look again.
        image_rate_hz: camera frames per simulated second in the log, besides every decision frame.
        state_rate_hz: rate of /tf and /joint_states in the log.
        demo_frame_rate_hz: when set (hsim collect), the camera stream runs at this rate through the
            whole episode and every streamed frame also gets a /hsim/label message (keypoint world poses,
            their visibility and the gripper command), from which training labels are made.
        gate_by_grasp: combine the policy's class probabilities with what the robot knows of itself
            (while it holds an object only that object's place is possible, while it holds nothing no
            place is, and "done" only once it has placed every object); the most probable possible class
            is taken.
        rigid_pairs: read two keypoints of one rigid body (a nut's handle and centre) as the strongest
            pair of peaks whose world distance is the body's (heightmap views; --no-rigid-pairs: each
            channel's own peak).
        follow_task_order: take the sub-task from the task's fixed order and the robot's own grasp
            record instead of the policy's class head (an ablation; the transporter baseline always does
            this).
        log_process: where the log is written: by default (None) in a writer process that renders the
            camera stream while the physics goes on, when workers is 1 and the machine has a second core;
            --log-inline (False) writes it in the episode's own process.
        stream_antialias: render the logged camera stream exactly like the perception frames (default:
            without multisampling, about half the cost in software GL; decision frames are always exact).
        randomize: draw the task's scene randomisation (the "randomization" block of its task file: light,
            surfaces, camera, clutter, layout) from each episode's seed at reset.
        variant: apply this named scene change (from --variants) at every reset instead.
        variants: file of named scene changes (default: scenes/<task>.variants.json beside the scene).
        resume: finish the run recorded in --out: keep its finished episodes (those listed in its
            summary.json) and run only the missing or interrupted seeds; refused when the scene,
            perception, checkpoint, seeds or another setting differ from the recorded ones.
        overwrite: replace the episodes and summary.json another run left in --out.
        faults: turn on these faults in the loop, each at its fixed level (see hsim.world.faults): camera (image
            noise sigma 5/255, 10% of frames dropped), depth (2% holes), actuation (5% torque noise, one
            control step of delay), push (one 0.5 N s push on a nut), nudge (the same at 0.03 N s),
            friction (finger friction halved), offset (every place's targets 3 mm off).
        device: where a learned perception's network runs: cpu (the default: the outcomes of the golden
            file), auto (CUDA when present) or cuda; Ray workers without --ray-gpus-per-worker use the CPU.
        ray: run the workers as Ray actors (:mod:`hsim.loop.ray_pool`; ``--ray [ADDRESS]``), None: local processes.
    """

    scene: Path = field(metadata={"positional": True})
    perception: str = field(default="seanet", metadata={"choices": tuple(POLICIES)})
    episodes: int = 10
    seed: int = 10000
    out_dir: Path | None = field(default=None, metadata={"flag": "--out"})
    workers: int = 1
    checkpoint: Path | None = None
    calibration: Path | None = None
    log: bool = True
    max_grasp_failures: int = 3
    max_looks: int = 3
    min_confidence: float = 0.5
    image_rate_hz: float = field(default=2.0, metadata={"flag": "--image-rate"})
    state_rate_hz: float = field(default=50.0, metadata={"flag": "--state-rate"})
    demo_frame_rate_hz: float | None = field(default=None, metadata={"cli": False})
    gate_by_grasp: bool = field(default=True, metadata={"flag": "--no-gate"})
    rigid_pairs: bool = field(default=True, metadata={"flag": "--no-rigid-pairs"})
    follow_task_order: bool = field(default=False, metadata={"flag": "--task-order"})
    log_process: bool | None = field(default=None, metadata={"flag": "--log-inline", "const": False})
    stream_antialias: bool = field(default=False, metadata={"flag": "--exact-stream"})
    randomize: bool = False
    variant: str | None = None
    variants: Path | None = None
    resume: bool = False
    overwrite: bool = False
    faults: tuple[str, ...] = field(default=(), metadata={"choices": tuple(FAULTS), "metavar": "FAULT"})
    device: str = field(default="cpu", metadata={"choices": ("auto", "cpu", "cuda")})
    ray: RayConfig | None = field(default=None, metadata={"cli": False})  # its flags: RayConfig's

    def __post_init__(self) -> None:
        object.__setattr__(self, "scene", Path(self.scene))
        object.__setattr__(self, "faults", tuple(dict.fromkeys(self.faults)))
        fault_spec(self.faults)  # an unknown name fails here, naming the choices
        if self.resume and self.overwrite:
            raise InvalidConfig("resume and overwrite exclude each other: pick one")
        if self.out_dir is None:  # the default folder: every run overwrites it (unless resuming it)
            object.__setattr__(self, "out_dir", DEFAULT_OUT_DIR)
            object.__setattr__(self, "overwrite", not self.resume)
        object.__setattr__(self, "out_dir", Path(self.out_dir))
        policy_entry(self.perception)  # an unknown name fails here, naming the choices
        for name in ("episodes", "workers", "max_looks"):
            if int(getattr(self, name)) < 1:
                raise InvalidConfig(f"{name} must be >= 1, got {getattr(self, name)!r}")
        if self.max_grasp_failures < 0:
            raise InvalidConfig(f"max_grasp_failures must be >= 0, got {self.max_grasp_failures!r}")
        if self.seed < 0:
            raise InvalidConfig(f"seed must be >= 0, got {self.seed}")
        for name in ("image_rate_hz", "state_rate_hz"):
            if not (math.isfinite(getattr(self, name)) and getattr(self, name) > 0):
                raise InvalidConfig(f"{name} must be a positive number, got {getattr(self, name)!r}")
        if self.log_process and self.workers > 1:
            raise InvalidConfig("log_process needs workers == 1 (pool workers log in-process)")
        if self.log_process and self.ray is not None:
            raise InvalidConfig("log_process needs local workers (Ray workers log in-process)")
        if self.log_process and (self.randomize or self.variant):
            raise InvalidConfig("log_process needs an unrandomised scene (randomised episodes log in-process)")
        if self.variants is not None:
            object.__setattr__(self, "variants", Path(self.variants))
        if not 0.0 <= self.min_confidence <= 1.0:
            raise InvalidConfig(f"min_confidence must be in [0, 1], got {self.min_confidence}")
        if self.demo_frame_rate_hz is not None:
            if not (math.isfinite(self.demo_frame_rate_hz) and self.demo_frame_rate_hz > 0):
                raise InvalidConfig(f"demo_frame_rate_hz must be positive, got {self.demo_frame_rate_hz}")
            object.__setattr__(self, "image_rate_hz", float(self.demo_frame_rate_hz))

    @property
    def fault_spec(self) -> FaultSpec:
        """The levels of the run's faults (all off by default)."""
        return fault_spec(self.faults)

    def worker_count(self) -> tuple[int, str | None]:
        """(the workers this run starts, a line saying why when fewer than asked): min(workers, episodes, CPUs)."""
        cpus = available_cpus()
        n = max(1, min(self.workers, self.episodes, cpus))
        if n == self.workers:
            return n, None
        return n, (f"--workers {self.workers} clamped to {n} (at most one worker per episode and per CPU: "
                   f"{self.episodes} episodes, {cpus} CPUs)")

    def randomization(self) -> RandomizationSpec | None:
        """The scene changes drawn at every reset: the variant's, the task's (``randomize``) or none."""
        from hsim.world.randomize import load_task_randomization, load_variants, variant
        from hsim.world.task import task_path_for

        if self.variant is not None:
            path = self.variants or self.scene.with_suffix(".variants.json")
            if not path.is_file():
                raise InvalidConfig(f"variants file {path} does not exist (pass --variants FILE)")
            return variant(load_variants(path), self.variant)
        if self.randomize:
            spec = load_task_randomization(task_path_for(self.scene))
            if spec is None:
                raise InvalidConfig(f"{task_path_for(self.scene)} has no 'randomization' block to draw from")
            return spec
        return None

    def load_scene(self) -> Scene:
        """The run's scene, compiled with its randomisation (if any)."""
        from hsim.scene import load

        return load(self.scene, randomization=self.randomization())

    @property
    def follows_task_order(self) -> bool:
        """Whether the sub-task comes from the task's order (asked for, or the policy's own way)."""
        return self.follow_task_order or policy_entry(self.perception).follows_task_order
