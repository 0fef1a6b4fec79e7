"""Where one SEA Net training step goes: augmentation, forward, backward, optimiser, and the hourglass by stage.

    python benchmarks/train_profile.py                     # nut assembly's heightmap, the default recipe
    python benchmarks/train_profile.py --width 0.125 --threads 1 --steps 10
    python benchmarks/train_profile.py --scene scenes/pick_place_can.xml --torch-profiler

The batch has the task's heightmap size (its grid from the task's view) and the recipe's batch size; the
cost of a step does not depend on what the images show, so they are random. Prints the median of
``--steps`` timed steps (after two warm-up steps) per phase in milliseconds, the forward plus backward
time of each hourglass stage, and with ``--torch-profiler`` torch's own table of the slowest operators.
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scene", type=Path, default=REPO / "scenes" / "nut_assembly.xml")
    ap.add_argument("--width", type=float, default=None, help="hourglass width (default: the recipe's)")
    ap.add_argument("--batch-size", type=int, default=None, help="default: the recipe's")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--steps", type=int, default=8, help="timed steps (default 8)")
    ap.add_argument("--torch-profiler", action="store_true", help="also print torch.profiler's operator table")
    args = ap.parse_args(argv)
    if not args.scene.is_file():
        print(f"train_profile: error: no scene at {args.scene}", file=sys.stderr)
        return 2

    import torch
    import torch.nn.functional as F

    from hsim.demos.train import view_for
    from hsim.scene import load
    from perception.networks.sea_net import Batch
    from perception.learning.task_train_config import TaskTrainConfig
    from perception.learning.task_training import augment_batch, build_task_model
    from perception.learning.training import _to_tensor

    torch.set_num_threads(args.threads)
    task = load(args.scene).task
    config = TaskTrainConfig(progress=False)
    config = replace(config, **{k: v for k, v in (("width", args.width), ("batch_size", args.batch_size))
                                if v is not None})
    view = view_for(task, config)
    h, w = view.input_hw((task.camera.height, task.camera.width))
    k, n = len(task.keypoints), config.batch_size
    model = build_task_model(k, config)
    opt = torch.optim.Adam(model.optimizer_groups(config.lr))
    rng = np.random.default_rng(0)
    images = rng.integers(0, 255, (n, h, w, config.in_channels), dtype=np.uint8)
    kps = rng.uniform(8, min(h, w) - 8, (n, k, 2)).astype(np.float32)
    vis = np.ones((n, k), bool)
    labels = torch.from_numpy(rng.integers(0, len(task.subtasks) + 1, n))
    grip = torch.from_numpy(rng.uniform(0, 1, n).astype(np.float32))

    phases: dict[str, list[float]] = {"augment": [], "forward": [], "backward": [], "optimiser": []}

    def step(record: bool) -> None:
        t0 = time.perf_counter()
        im, kp, vi = augment_batch(images, kps, vis, rng, view, config.max_shift_px, config.max_rotation_deg)
        batch = Batch(_to_tensor(im, False), torch.from_numpy(kp), labels, torch.from_numpy(vi), grip)
        t1 = time.perf_counter()
        model.train()
        loss, _ = model.loss(batch)
        t2 = time.perf_counter()
        opt.zero_grad(set_to_none=True)
        loss.backward()
        t3 = time.perf_counter()
        opt.step()
        t4 = time.perf_counter()
        if record:
            for name, dt in zip(phases, (t1 - t0, t2 - t1, t3 - t2, t4 - t3)):
                phases[name].append(dt)

    for _ in range(2):
        step(False)
    for _ in range(args.steps):
        step(True)
    total = sum(float(np.median(v)) for v in phases.values())
    print(f"{args.scene.name}: heightmap {h}x{w}, {config.in_channels} channel(s), batch {n}, width {config.width}, "
          f"{args.threads} thread(s)")
    for name, v in phases.items():
        med = float(np.median(v))
        print(f"  {name:<10} {1000 * med:8.1f} ms  {100 * med / total:5.1f}%")
    print(f"  {'step':<10} {1000 * total:8.1f} ms  -> {config.steps} steps ~ {total * config.steps / 60:.1f} min "
          "(without validation)")

    hg = model.hourglass
    x = torch.from_numpy(rng.random((n, config.in_channels, h, w), dtype=np.float32))
    stages = [("stem", lambda t: F.relu(hg.stem(t))), ("stage2", hg.stage2), ("stage3", hg.stage3),
              ("stage4", hg.stage4), ("stage5", hg.stage5), ("stage6", hg.stage6)]
    up = lambda s: (lambda t: s(F.interpolate(t, scale_factor=2.0, mode="bilinear", align_corners=False)))  # noqa: E731
    stages += [("up+stage7", up(hg.stage7)), ("up+stage8", up(hg.stage8)), ("up+stage9", up(hg.stage9))]
    print("  hourglass, forward + backward per stage:")
    for name, f in stages:
        inp = x.detach().requires_grad_(True)
        f(inp).sum().backward()
        t0 = time.perf_counter()
        for _ in range(3):
            y = f(inp)
            y.sum().backward()
        print(f"    {name:<10} {tuple(inp.shape[1:])} -> {tuple(y.shape[1:])}  {1000 * (time.perf_counter() - t0) / 3:7.1f} ms")
        x = y.detach()
    if args.torch_profiler:
        from torch.profiler import ProfilerActivity, profile

        with profile(activities=[ProfilerActivity.CPU]) as prof:
            for _ in range(3):
                step(False)
        print(prof.key_averages().table(sort_by="self_cpu_time_total", row_limit=12))
    return 0


if __name__ == "__main__":
    sys.exit(main())
