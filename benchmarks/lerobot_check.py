"""An ``hsim export --lerobot`` dataset read by LeRobot itself, in LeRobot's own environment.

LeRobot 0.4 needs a torch older than hsim's, so it lives in a virtual environment of its own
(about 8 GB with its CUDA wheels; nothing of hsim is installed there)::

    python -m venv ~/lerobot-venv && ~/lerobot-venv/bin/pip install "lerobot==0.4.4" "torch<2.11"

The check has two steps, one per environment:

    # 1. hsim's environment: the reference, from the episode files themselves (the labelled frames'
    #    RGB, the depth rendered at each frame's logged state, the logged joints, the log's times)
    python benchmarks/lerobot_check.py reference runs/demos runs/lerobot/nut_assembly runs/lerobot/ref.npz
    # 2. LeRobot's: LeRobotDataset(repo_id, root=OUT), every frame, against the reference; then a tiny
    #    LeRobot ACT policy trains 20 steps on it with `lerobot-train`
    ~/lerobot-venv/bin/python benchmarks/lerobot_check.py check runs/lerobot/nut_assembly runs/lerobot/ref.npz

Step 2 prints len(ds), the frames checked, the minimum PSNR of the decoded RGB, the largest timestamp
error, the largest depth, joint and wrench differences (0: exact), and the training's last loss; exit 1 when a figure
misses its bar (PSNR >= 35 dB, timestamps within LeRobot's 1e-4 s, depth exact).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
# torchcodec, LeRobot's default decoder, needs the system's FFmpeg libraries; PyAV brings its own
VIDEO_BACKEND = "pyav"


def reference(demos: Path, out: Path, ref: Path) -> int:
    """In hsim's environment: what the export should read back as, from the MCAP files."""
    from hsim.demos.labelling import label_demo
    from hsim.demos.rerender import FrameRenderer
    from hsim.export.lerobot import _episodes_of
    from hsim.log.reader import read_episode
    from hsim.scene import load

    info = json.loads((out / "meta" / "info.json").read_text())
    scene_path, files = _episodes_of(demos)
    files = files[:info["total_episodes"]]
    scene = load(scene_path)
    arm = list(scene.task.robot.arm_joints)
    rgb, depth, joints, t_rel, episode, wrench = [], [], [], [], [], []
    with FrameRenderer(scene, rgb=False) as renderer:
        for i, path in enumerate(files):
            log = read_episode(path)
            demo = label_demo(path, scene.task, log=log)
            rgb.append(demo.images_rgb)
            depth += [renderer.render(s).depth_m for s in demo.states]
            joints += [[s.joint_qpos[j] for j in arm] for s in demo.states]
            t_rel.append(demo.t_s - demo.t_s[0])
            episode.append(np.full(len(demo.t_s), i))
            wrist = {round(r.t_s, 6): r.message for r in log.wrist}
            wrench += [[*m.external_force_world_N, *m.external_torque_site_Nm] if (m := wrist.get(round(float(t), 6)))
                       else None for t in demo.t_s]
    np.savez_compressed(ref, rgb=np.concatenate(rgb), depth=np.stack(depth).astype(np.float32),
                        joints=np.asarray(joints, np.float32), t_rel=np.concatenate(t_rel),
                        episode=np.concatenate(episode),
                        **({} if any(w is None for w in wrench) else {"wrench": np.asarray(wrench, np.float32)}))
    print(f"reference: {len(depth)} frames of {len(files)} episodes in {ref}")
    return 0


def _psnr_db(a: np.ndarray, b: np.ndarray) -> float:
    mse = float(np.mean((a.astype(np.float64) - b.astype(np.float64)) ** 2))
    return float("inf") if mse == 0 else 10.0 * np.log10(255.0 ** 2 / mse)


def check(out: Path, ref_path: Path, train_steps: int) -> int:
    """In LeRobot's environment: load with LeRobotDataset, iterate every frame, compare, train a policy."""
    from lerobot.datasets.lerobot_dataset import CODEBASE_VERSION, LeRobotDataset

    info = json.loads((out / "meta" / "info.json").read_text())
    repo_id = info["hsim"]["repo_id"]
    video_key = next(k for k, f in info["features"].items() if f["dtype"] == "video")
    with np.load(ref_path) as blob:  # every array decompressed once (an NpzFile reads it again on each access)
        ref = {k: blob[k] for k in blob.files}
    t0 = time.perf_counter()
    ds = LeRobotDataset(repo_id, root=out, video_backend=VIDEO_BACKEND)
    figures = {"lerobot_codebase": CODEBASE_VERSION, "len": len(ds), "reference_frames": int(len(ref["t_rel"])),
               "episodes": ds.num_episodes, "fps": ds.fps}
    psnr, dt, ddepth, djoint, dwrench, subtasks = [], [], 0.0, 0.0, 0.0, set()
    for i in range(len(ds)):
        item = ds[i]
        rgb = (item[video_key].permute(1, 2, 0).numpy() * 255.0).round().clip(0, 255).astype(np.uint8)
        psnr.append(_psnr_db(rgb, ref["rgb"][i]))
        dt.append(abs(float(item["timestamp"]) - float(ref["t_rel"][i])))
        ddepth = max(ddepth, float(np.abs(item["observation.depth"].numpy() - ref["depth"][i]).max()))
        n_arm = ref["joints"].shape[1]
        djoint = max(djoint, float(np.abs(item["observation.state"].numpy()[:n_arm] - ref["joints"][i]).max()))
        if "wrench" in ref:  # the contact wrench at the frame, as /hsim/wrist logged it
            dwrench = max(dwrench, float(np.abs(item["observation.wrench"].numpy() - ref["wrench"][i]).max()))
        subtasks.add(item.get("subtask"))
    figures.update(read_s=round(time.perf_counter() - t0, 1), min_psnr_db=round(min(psnr), 2),
                   max_timestamp_error_s=max(dt), max_depth_error_m=ddepth, max_joint_error_rad=djoint,
                   max_wrench_error=dwrench if "wrench" in ref else None,
                   subtasks=sorted(s for s in subtasks if s is not None))
    ok = (len(ds) == figures["reference_frames"] and min(psnr) >= 35.0 and max(dt) <= 1e-4 and ddepth == 0.0
          and djoint == 0.0 and dwrench == 0.0)
    if train_steps:
        figures["train"] = train(out, repo_id, train_steps)
        ok = ok and figures["train"]["returncode"] == 0
    print(json.dumps(figures, indent=1))
    return 0 if ok else 1


def train(out: Path, repo_id: str, steps: int) -> dict:
    """``lerobot-train`` of a tiny ACT policy for ``steps`` steps on the CPU."""
    exe = Path(sys.executable).with_name("lerobot-train")
    with tempfile.TemporaryDirectory(prefix="hsim-lerobot-train-") as tmp:
        argv = [str(exe), f"--dataset.repo_id={repo_id}", f"--dataset.root={out}",
                f"--dataset.video_backend={VIDEO_BACKEND}", "--policy.type=act",
                "--policy.device=cpu", "--policy.push_to_hub=false", "--policy.chunk_size=8",
                "--policy.n_action_steps=8", "--policy.dim_model=64", "--policy.dim_feedforward=128",
                "--policy.n_encoder_layers=1", "--policy.n_decoder_layers=1", "--policy.use_vae=false",
                "--policy.pretrained_backbone_weights=null",
                f"--steps={steps}", "--batch_size=4", "--num_workers=0", "--eval_freq=0", "--save_checkpoint=false",
                "--log_freq=5", "--wandb.enable=false", f"--output_dir={tmp}/out"]
        t0 = time.perf_counter()
        proc = subprocess.run(argv, capture_output=True, text=True)
        lines = [ln for ln in (proc.stdout + proc.stderr).splitlines() if "loss:" in ln]
    return {"returncode": proc.returncode, "seconds": round(time.perf_counter() - t0, 1),
            "last_log": lines[-1].strip() if lines else (proc.stderr.strip().splitlines() or [""])[-1][-400:]}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="step", required=True)
    r = sub.add_parser("reference", help="hsim's environment: the reference frames from the episode files")
    r.add_argument("demos", type=Path)
    r.add_argument("out", type=Path, help="the exported dataset")
    r.add_argument("ref", type=Path, help="the .npz to write")
    c = sub.add_parser("check", help="LeRobot's environment: load, iterate, compare, train")
    c.add_argument("out", type=Path)
    c.add_argument("ref", type=Path)
    c.add_argument("--train-steps", type=int, default=20, help="lerobot-train steps of a tiny ACT (0: none)")
    args = ap.parse_args(argv)
    for p in [args.out, *([args.demos] if args.step == "reference" else [args.ref])]:
        if not p.exists():
            print(f"lerobot_check: error: {p} does not exist", file=sys.stderr)
            return 2
    return reference(args.demos, args.out, args.ref) if args.step == "reference" else \
        check(args.out, args.ref, args.train_steps)


if __name__ == "__main__":
    sys.exit(main())
