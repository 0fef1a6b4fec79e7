"""Demonstrations as a LeRobot v3.0 dataset: ``hsim export DEMOS --lerobot OUT``.

One dataset per ``hsim collect`` folder, laid out as LeRobot 0.4's
``LeRobotDataset`` reads it (``src/lerobot/datasets/utils.py``)::

    OUT/meta/info.json                       codebase_version v3.0, fps, features, path templates
    OUT/meta/stats.json                      per feature: min, max, mean, std, count
    OUT/meta/tasks.parquet                   the episode's instruction -> task_index
    OUT/meta/subtasks.parquet                hsim's sub-tasks (and "done") -> subtask_index
    OUT/meta/episodes/chunk-000/file-000.parquet   per episode: length, rows, video span, success, calibration
    OUT/data/chunk-000/file-000.parquet      one row per camera frame
    OUT/videos/observation.images.<camera>/chunk-000/file-000.mp4   every episode's frames, one after another

A row is one logged demonstration frame (the camera stream of ``hsim
collect``, at its frame rate: the dataset's fps). Its features:

- ``observation.images.<camera>``: the logged RGB frame, in the video (H.264, yuv444p, CRF
  :data:`VIDEO_CRF`: near lossless, see the round-trip test for the PSNR);
- ``observation.depth``: (H, W) float32 metres, in the parquet (LeRobot has no lossless depth video).
  The stream logs RGB only, so the depth is rendered again from the frame's logged state (joint
  encoders and ``/tf``), the way training re-renders frames (:mod:`hsim.demos.rerender`);
- ``observation.state``: the arm's joint positions (rad), the fingers' opening (a fraction of open)
  and the grip site's world pose (x, y, z m; qw, qx, qy, qz) by forward kinematics of those joints;
- ``action``: the arm's joint positions at the next frame (what its trajectory commanded it to
  reach; the last frame repeats its own), the grip pose there, and the gripper command of this
  frame (1 closed, 0 open, as ``/hsim/label`` logs it);
- ``observation.wrench``: the contact wrench on the hand the wrist sensor measured at the frame (``/hsim/wrist``:
  force in the world frame, N; torque about the sensor's site in its frame, N m; the hand's weight taken off),
  when every frame of every episode has one (logs written before hsim logged the sensor have none);
- ``observation.keypoints_uv`` (u, v pixels per keypoint, 0 where not visible) and
  ``observation.keypoints_visible`` (1/0): the labels SEA Net trains on;
- ``subtask_index``: the frame's sub-task as hsim labels it from the finger opening alone
  (:func:`hsim.demos.labelling.label_demo`); ``task_index``: the episode's instruction.

The calibration (K, T_world_cam) of each episode is in its row of ``meta/episodes`` and the task's
in ``info.json``'s ``hsim`` block. The dataset is written into a hidden folder beside OUT and renamed
to OUT at the end: a stopped or failed export leaves no OUT.
"""

from __future__ import annotations

import json
import os
import shutil
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from hsim.errors import HsimError, InvalidConfig

CODEBASE_VERSION = "v3.0"
VIDEO_CODEC = "libx264"
VIDEO_PIX_FMT = "yuv444p"
VIDEO_CRF = 4
CHUNK = "chunk-000/file-000"
#: The video's and the depth's statistics (stats.json) are over every this-many-th frame.
IMAGE_STATS_STRIDE = 10


class ExportError(HsimError):
    """A folder or file that cannot be exported (not a demonstrations folder, no camera stream, OUT exists)."""


@dataclass(frozen=True)
class LeRobotExportRequest:
    """What ``hsim export`` does.

    Attributes:
        demos: a ``hsim collect`` folder (its ``summary.json`` and episode files).
        out: the dataset folder to write; it must not exist.
        repo_id: the dataset's name in its ``info.json`` (default ``hsim/<task>``).
        max_episodes: export only the first N episodes (None: all).
        progress: a progress bar.
    """

    demos: Path = field(metadata={"positional": True, "metavar": "DEMOS_DIR"})
    out: Path | None = field(default=None, metadata={"flag": "--lerobot", "metavar": "OUT"})
    repo_id: str | None = None
    max_episodes: int | None = None
    progress: bool = field(default=True, metadata={"cli": False})

    def __post_init__(self) -> None:
        object.__setattr__(self, "demos", Path(self.demos))
        if self.out is None:
            raise InvalidConfig("say where the dataset goes: --lerobot OUT (a folder that does not exist yet)")
        object.__setattr__(self, "out", Path(self.out))
        if self.max_episodes is not None and self.max_episodes < 1:
            raise InvalidConfig(f"max_episodes must be >= 1, got {self.max_episodes}")


# -- reading the folder --------------------------------------------------------------------


def _episodes_of(demos: Path) -> tuple[Path, list[Path]]:
    """(scene, episode files in seed order) of a collect folder."""
    if not demos.is_dir():
        raise ExportError(f"{demos} is not a folder of demonstrations (record some with `hsim collect`)")
    summary_path = demos / "summary.json"
    try:
        summary = json.loads(summary_path.read_text())
        scene = Path(summary["scene"])
        listed = [e for e in summary["episodes_list"] if e.get("mcap")]
    except FileNotFoundError:
        raise ExportError(f"{demos} is not a run folder: it has no summary.json (record demonstrations with "
                          f"`hsim collect`)") from None
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise ExportError(f"{summary_path}: unreadable run summary ({type(exc).__name__}: {exc})") from None
    files = [demos / Path(e["mcap"]).name for e in sorted(listed, key=lambda e: e["seed"])]
    files = [f for f in files if f.is_file()]
    if not files:
        raise ExportError(f"{demos} lists no episode file to export")
    return scene, files


# -- one episode ---------------------------------------------------------------------------------


@dataclass
class _Episode:
    seed: int
    success: bool
    t_s: np.ndarray
    rgb: np.ndarray
    depth_m: np.ndarray
    state: np.ndarray
    action: np.ndarray
    keypoints_uv: np.ndarray
    visible: np.ndarray
    subtask: np.ndarray
    K: np.ndarray
    T_world_cam: np.ndarray
    wrench: np.ndarray | None = None  # (N, 6) force_world_N, torque_site_Nm; None: a frame without /hsim/wrist


def _grip_pose(data: Any, site_id: int) -> np.ndarray:
    import mujoco

    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, data.site_xmat[site_id])
    return np.concatenate([data.site_xpos[site_id], quat])


def _read_episode(path: Path, scene: Any, renderer: Any, robot: Any) -> _Episode:
    from hsim.demos.labelling import NoDemonstrations, label_demo
    from hsim.log.reader import read_episode

    task = scene.task
    log = read_episode(path)
    try:
        demo = label_demo(path, task, log=log)
    except NoDemonstrations as exc:
        raise ExportError(str(exc)) from None
    cal = log.calibrations[0]  # (label_demo checked it has the camera's pose)
    arm = list(task.robot.arm_joints)
    depth, state, closed = [], [], []
    command = {round(r.t_s, 6): r.message.gripper_closed for r in log.labels}
    wrist = {round(r.t_s, 6): r.message for r in log.wrist}
    at_frames = [wrist.get(round(float(t), 6)) for t in demo.t_s]
    wrench = None if any(m is None for m in at_frames) else np.array(
        [[*m.external_force_world_N, *m.external_torque_site_Nm] for m in at_frames], dtype=np.float32)
    for st, t in zip(demo.states, demo.t_s):
        depth.append(renderer.depth_m(st))  # (sets the state: forward kinematics of the logged joints)
        q = np.array([st.joint_qpos[j] for j in arm])
        state.append(np.concatenate([q, [st.gripper_opening(task)], _grip_pose(renderer.data, robot.grip_site_id)]))
        closed.append(1.0 if command.get(round(float(t), 6), False) else 0.0)
    state_arr = np.asarray(state, dtype=np.float32)
    n_arm = len(arm)
    nxt = np.concatenate([state_arr[1:], state_arr[-1:]])  # the next frame's (the last: its own)
    action = np.concatenate([nxt[:, :n_arm], nxt[:, n_arm + 1:], np.asarray(closed, np.float32)[:, None]], 1)
    return _Episode(seed=demo.seed, success=demo.success, t_s=demo.t_s, rgb=demo.images_rgb,
                    depth_m=np.stack(depth).astype(np.float32), state=state_arr, action=action.astype(np.float32),
                    keypoints_uv=demo.keypoints_uv.reshape(len(demo.t_s), -1).astype(np.float32),
                    visible=demo.visible.astype(np.float32), subtask=demo.labels.astype(np.int64),
                    K=np.asarray(cal.K, float), T_world_cam=np.asarray(cal.T_world_cam, float), wrench=wrench)


def _read_all(files: list[Path], scene: Any, progress: bool) -> list[_Episode]:
    """Every episode of ``files``, in order (one process: a pool of spawned readers hung on 50 episodes)."""
    from tqdm import tqdm

    from controllers import bind
    from hsim.demos.rerender import FrameRenderer

    robot = bind(scene.task.robot, scene.model)
    episodes = []
    with FrameRenderer(scene, rgb=False) as renderer, \
            tqdm(total=len(files), desc="export", unit="episode", disable=not progress) as bar:
        for f in files:
            episodes.append(_read_episode(f, scene, renderer, robot))
            bar.update(1)
    return episodes


def _fps(episodes: list[_Episode], path_of: dict[int, Path]) -> int:
    """The stream's frame rate, one whole number of frames per second for every episode."""
    rates = set()
    for ep in episodes:
        if len(ep.t_s) < 2:
            raise ExportError(f"{path_of[ep.seed]}: fewer than 2 camera frames")
        dt = np.diff(ep.t_s)
        rate = 1.0 / float(np.median(dt))
        if abs(rate - round(rate)) > 1e-3 or np.abs(dt - 1.0 / round(rate)).max() > 1e-4:
            raise ExportError(f"{path_of[ep.seed]}: its frames are not evenly spaced at a whole number of frames "
                              f"per second (LeRobot's fps)")
        rates.add(int(round(rate)))
    if len(rates) != 1:
        raise ExportError(f"the episodes were streamed at different frame rates {sorted(rates)}")
    return rates.pop()


# -- writing ------------------------------------------------------------------------------------


def _feature(dtype: str, shape: tuple[int, ...], names: list[str] | None) -> dict[str, Any]:
    return {"dtype": dtype, "shape": list(shape), "names": names}


def _stats(x: np.ndarray, axis: tuple[int, ...]) -> dict[str, Any]:
    x = x.astype(np.float64)
    return {"min": x.min(axis).tolist(), "max": x.max(axis).tolist(), "mean": x.mean(axis).tolist(),
            "std": x.std(axis).tolist(), "count": [int(np.prod([x.shape[a] for a in axis]))]}


def _write_video(path: Path, frames: np.ndarray, fps: int) -> None:
    import av

    path.parent.mkdir(parents=True, exist_ok=True)
    h, w = frames.shape[1:3]
    with av.open(str(path), "w") as container:
        stream = container.add_stream(VIDEO_CODEC, rate=fps)
        stream.width, stream.height, stream.pix_fmt = w, h, VIDEO_PIX_FMT
        stream.options = {"crf": str(VIDEO_CRF), "g": "2"}  # a keyframe every 2 frames: exact seeks
        for rgb in frames:
            for packet in stream.encode(av.VideoFrame.from_ndarray(np.ascontiguousarray(rgb), format="rgb24")):
                container.mux(packet)
        for packet in stream.encode():
            container.mux(packet)


def _list_column(rows: np.ndarray, pa: Any) -> Any:
    """A (N, n) float32 array as a parquet column of fixed-size lists."""
    return pa.FixedSizeListArray.from_arrays(pa.array(rows.reshape(-1), pa.float32()), rows.shape[1])


@dataclass(frozen=True)
class _Frames:
    """Every episode's frames one after another: the rows of the data file, the video's frames.

    Attributes:
        lengths: frames per episode; starts: (E,) int64 the row of each episode's first frame.
        columns: the episodes' ``rgb``, ``depth_m``, ``state``, ``action``, ``keypoints_uv``, ``visible``
            and ``subtask`` arrays (and ``wrench`` when every episode has it), concatenated along the frames.
        timestamp_s: (N,) float32 each frame's time since its episode's first frame, on the fps grid.
        fps: frames per second.
    """

    lengths: list[int]
    starts: np.ndarray
    columns: dict[str, np.ndarray]
    timestamp_s: np.ndarray
    fps: int

    @property
    def total(self) -> int:
        """Frames of all episodes."""
        return int(sum(self.lengths))


def _concatenate(episodes: list[_Episode], fps: int) -> _Frames:
    """The episodes' frames one after another, at ``fps``."""
    n = [len(e.t_s) for e in episodes]
    starts = np.concatenate([[0], np.cumsum(n)[:-1]]).astype(np.int64)
    cat = {k: np.concatenate([getattr(e, k) for e in episodes]) for k in
           ("rgb", "depth_m", "state", "action", "keypoints_uv", "visible", "subtask")}
    if all(e.wrench is not None for e in episodes):
        cat["wrench"] = np.concatenate([e.wrench for e in episodes])
    timestamp = np.concatenate([np.arange(k) / fps for k in n]).astype(np.float32)
    return _Frames(lengths=n, starts=starts, columns=cat, timestamp_s=timestamp, fps=fps)


def _instruction(task: Any) -> str:
    """The episodes' task (LeRobot's instruction): the task's name and its sub-tasks in order."""
    return f"{task.name}: " + ", then ".join(n.replace("_", " ") for n in task.subtask_names)


def _data_table(frames: _Frames, cam: Any) -> Any:
    """``data/``'s table: one row per frame (its depth a list of the image's rows)."""
    import pyarrow as pa

    n, total, cat = frames.lengths, frames.total, frames.columns
    depth_col = pa.ListArray.from_arrays(
        pa.array(np.arange(0, total * cam.height + 1, cam.height, dtype=np.int32)),
        _list_column(cat["depth_m"].reshape(total * cam.height, cam.width), pa))
    wrench = {"observation.wrench": _list_column(cat["wrench"], pa)} if "wrench" in cat else {}
    return pa.table({
        "observation.state": _list_column(cat["state"], pa),
        **wrench,
        "action": _list_column(cat["action"], pa),
        "observation.depth": depth_col,
        "observation.keypoints_uv": _list_column(cat["keypoints_uv"], pa),
        "observation.keypoints_visible": _list_column(cat["visible"], pa),
        "subtask_index": pa.array(cat["subtask"], pa.int64()),
        "timestamp": pa.array(frames.timestamp_s, pa.float32()),
        "frame_index": pa.array(np.concatenate([np.arange(k) for k in n]), pa.int64()),
        "episode_index": pa.array(np.repeat(np.arange(len(n)), n), pa.int64()),
        "index": pa.array(np.arange(total), pa.int64()),
        "task_index": pa.array(np.zeros(total, np.int64), pa.int64()),
    })


def _episodes_table(episodes: list[_Episode], frames: _Frames, video_key: str, instruction: str) -> Any:
    """``meta/episodes/``'s table: per episode its rows, its span of the video, hsim's seed, success and calibration."""
    import pyarrow as pa

    n, starts, fps = frames.lengths, frames.starts, frames.fps
    return pa.table({
        "episode_index": pa.array(np.arange(len(n)), pa.int64()),
        "tasks": pa.array([[instruction]] * len(n), pa.list_(pa.string())),
        "length": pa.array(n, pa.int64()),
        "data/chunk_index": pa.array([0] * len(n), pa.int64()),
        "data/file_index": pa.array([0] * len(n), pa.int64()),
        "dataset_from_index": pa.array(starts, pa.int64()),
        "dataset_to_index": pa.array(starts + np.asarray(n), pa.int64()),
        f"videos/{video_key}/chunk_index": pa.array([0] * len(n), pa.int64()),
        f"videos/{video_key}/file_index": pa.array([0] * len(n), pa.int64()),
        f"videos/{video_key}/from_timestamp": pa.array(starts / fps, pa.float64()),
        f"videos/{video_key}/to_timestamp": pa.array((starts + np.asarray(n)) / fps, pa.float64()),
        "meta/episodes/chunk_index": pa.array([0] * len(n), pa.int64()),
        "meta/episodes/file_index": pa.array([0] * len(n), pa.int64()),
        "hsim/seed": pa.array([e.seed for e in episodes], pa.int64()),
        "hsim/success": pa.array([e.success for e in episodes], pa.bool_()),
        "hsim/K": _list_column(np.stack([e.K.reshape(-1) for e in episodes]), pa),
        "hsim/T_world_cam": _list_column(np.stack([e.T_world_cam.reshape(-1) for e in episodes]), pa),
    })


def _features(task: Any, frames: _Frames, video_key: str) -> dict[str, Any]:
    """``info.json``'s features: each column's dtype, shape and the names of its values (units in them)."""
    cam = task.camera
    arm = list(task.robot.arm_joints)
    kp_names = [f"{k}_{a}" for k in task.keypoint_names for a in ("u", "v")]
    pose = ["x_m", "y_m", "z_m", "qw", "qx", "qy", "qz"]
    cat = frames.columns
    return {
        video_key: {"dtype": "video", "shape": [cam.height, cam.width, 3], "names": ["height", "width", "channels"],
                    "info": {"video.height": cam.height, "video.width": cam.width, "video.codec": "h264",
                             "video.pix_fmt": VIDEO_PIX_FMT, "video.is_depth_map": False, "video.fps": frames.fps,
                             "video.channels": 3, "has_audio": False}},
        "observation.depth": _feature("float32", (cam.height, cam.width), ["height", "width"]),
        "observation.state": _feature("float32", (cat["state"].shape[1],),
                                      [f"{j}_rad" for j in arm] + ["gripper_opening"] + [f"grip_{p}" for p in pose]),
        **({"observation.wrench": _feature("float32", (6,), ["force_x_N", "force_y_N", "force_z_N", "torque_x_Nm",
                                                             "torque_y_Nm", "torque_z_Nm"])}
           if "wrench" in cat else {}),
        "action": _feature("float32", (cat["action"].shape[1],),
                           [f"{j}_next_rad" for j in arm] + [f"grip_next_{p}" for p in pose] + ["gripper_close"]),
        "observation.keypoints_uv": _feature("float32", (len(kp_names),), kp_names),
        "observation.keypoints_visible": _feature("float32", (len(task.keypoint_names),), list(task.keypoint_names)),
        "subtask_index": _feature("int64", (1,), None),
        "timestamp": _feature("float32", (1,), None),
        "frame_index": _feature("int64", (1,), None),
        "episode_index": _feature("int64", (1,), None),
        "index": _feature("int64", (1,), None),
        "task_index": _feature("int64", (1,), None),
    }


def _info(scene: Any, episodes: list[_Episode], frames: _Frames, features: dict[str, Any],
          repo_id: str) -> dict[str, Any]:
    """``info.json``: LeRobot's layout (version, fps, sizes, path templates, features) and hsim's block."""
    task = scene.task
    n = frames.lengths
    return {
        "codebase_version": CODEBASE_VERSION, "robot_type": "panda", "total_episodes": len(n),
        "total_frames": frames.total, "total_tasks": 1, "chunks_size": 1000, "data_files_size_in_mb": 100,
        "video_files_size_in_mb": 200, "fps": frames.fps, "splits": {"train": f"0:{len(n)}"},
        "data_path": "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet",
        "video_path": "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4",
        "features": features,
        "hsim": {"repo_id": repo_id, "task": task.name, "scene": str(scene.path), "camera": task.camera.name,
                 "subtasks": [*task.subtask_names, "done"], "keypoints": list(task.keypoint_names),
                 "K": episodes[0].K.tolist(), "T_world_cam": episodes[0].T_world_cam.tolist(),
                 "depth": "re-rendered from each frame's logged state (the stream logs RGB only)",
                 "action": "the next frame's joint positions and grip pose, this frame's gripper command"},
    }


def _dataset_stats(frames: _Frames, table: Any, video_key: str) -> dict[str, Any]:
    """``stats.json``: min, max, mean, std and count of every feature (the images' from every
    :data:`IMAGE_STATS_STRIDE`-th frame, as LeRobot samples frames for its own; rgb in [0, 1])."""
    cat, total = frames.columns, frames.total
    rgb = cat["rgb"][::IMAGE_STATS_STRIDE].reshape(-1, 3).astype(np.float32) / 255.0
    stats = {
        video_key: {k: np.asarray(v).reshape(3, 1, 1).tolist() if k != "count" else v
                    for k, v in _stats(rgb, (0,)).items()},
        # one value for every pixel, shaped to broadcast over (H, W)
        "observation.depth": {k: [v] if k == "count" else [[float(v[0])]]
                              for k, v in _stats(cat["depth_m"][::IMAGE_STATS_STRIDE].reshape(-1, 1), (0,)).items()},
    }
    for key, arr in (("observation.state", cat["state"]), ("action", cat["action"]),
                     ("observation.keypoints_uv", cat["keypoints_uv"]),
                     ("observation.keypoints_visible", cat["visible"]),
                     ("subtask_index", cat["subtask"][:, None].astype(np.float64)),
                     ("timestamp", frames.timestamp_s[:, None]),
                     ("frame_index", table["frame_index"].to_numpy()[:, None]),
                     ("episode_index", table["episode_index"].to_numpy()[:, None]),
                     ("index", np.arange(total)[:, None]), ("task_index", np.zeros((total, 1)))):
        stats[key] = _stats(np.asarray(arr), (0,))
    if "wrench" in cat:
        stats["observation.wrench"] = _stats(cat["wrench"], (0,))
    return stats


def _write(folder: Path, episodes: list[_Episode], fps: int, scene: Any, repo_id: str) -> dict[str, Any]:
    """Write the episodes as a LeRobot v3.0 dataset into ``folder`` (the layout of this module's docstring).

    Returns the dataset's figures: episodes, frames, fps and the video's feature key.
    """
    import pyarrow.parquet as pq

    task = scene.task
    video_key = f"observation.images.{task.camera.name}"
    subtasks = [*task.subtask_names, "done"]
    instruction = _instruction(task)
    frames = _concatenate(episodes, fps)
    table = _data_table(frames, task.camera)
    (folder / "data" / "chunk-000").mkdir(parents=True)
    pq.write_table(table, folder / "data" / f"{CHUNK}.parquet")
    _write_video(folder / "videos" / video_key / f"{CHUNK}.mp4", frames.columns["rgb"], fps)  # one after another
    meta = folder / "meta"
    (meta / "episodes" / "chunk-000").mkdir(parents=True)
    pq.write_table(_episodes_table(episodes, frames, video_key, instruction), meta / "episodes" / f"{CHUNK}.parquet")
    import pandas as pd  # (LeRobot reads these two with pandas: the name is the frame's index)

    pd.DataFrame({"task_index": [0]}, index=pd.Index([instruction], name="task")).to_parquet(meta / "tasks.parquet")
    pd.DataFrame({"subtask_index": list(range(len(subtasks)))},
                 index=pd.Index(subtasks, name="subtask")).to_parquet(meta / "subtasks.parquet")
    info = _info(scene, episodes, frames, _features(task, frames, video_key), repo_id)
    (meta / "info.json").write_text(json.dumps(info, indent=2))
    (meta / "stats.json").write_text(json.dumps(_dataset_stats(frames, table, video_key), indent=2))
    return {"episodes": len(episodes), "frames": frames.total, "fps": fps, "video_key": video_key}


def export_lerobot(request: LeRobotExportRequest) -> dict[str, Any]:
    """Write ``request.demos`` as a LeRobot v3.0 dataset in ``request.out``; returns its figures."""
    from hsim.scene import load

    out = request.out
    if out.exists():
        raise ExportError(f"{out} exists; export into a new folder (LeRobot datasets are written whole)")
    try:
        import av  # noqa: F401
        import pyarrow  # noqa: F401
    except ImportError:
        raise ExportError('the LeRobot export needs pyarrow and av: pip install -e ".[lerobot]"') from None
    scene_path, files = _episodes_of(request.demos)
    if request.max_episodes is not None:
        files = files[:request.max_episodes]
    scene = load(scene_path)
    partial = out.parent / f".{out.name}.partial-{os.getpid()}"
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        partial.mkdir()
        episodes = _read_all(files, scene, request.progress)
        path_of = {ep.seed: path for ep, path in zip(episodes, files)}
        fps = _fps(episodes, path_of)
        figures = _write(partial, episodes, fps, scene, request.repo_id or f"hsim/{scene.task.name}")
        partial.rename(out)
    except BaseException:
        shutil.rmtree(partial, ignore_errors=True)
        raise
    return {"out": str(out), **figures}


__all__ = ["CODEBASE_VERSION", "ExportError", "LeRobotExportRequest", "export_lerobot"]
