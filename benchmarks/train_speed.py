"""The default SEA Net training recipe against a shorter one: both times, both closed-loop figures.

    python benchmarks/train_speed.py --demos runs/demos50                    # nut assembly, 100 seeds each
    python benchmarks/train_speed.py --scene scenes/stack.xml --demos runs/demos_stack --episodes 50
    python benchmarks/train_speed.py --demos runs/demos50 --skip-default     # only the short recipe

Both recipes run ``hsim train``'s own code (:func:`hsim.demos.train.train_from_demos`) on the same
demonstrations, one after the other in this process, with the same thread count: labelling and
re-rendering, then training, each timed. "default" is :class:`~perception.learning.task_train_config.TaskTrainConfig`'s
default, the recipe of every shipped checkpoint (1600 steps, every held-out frame validated every 200
steps); "short" is ``SHORT`` below (half the steps, validations on every 4th held-out frame every 100
steps, stopped after 3 without a better score), or ``--short`` settings of your own. Each checkpoint then
runs SEA Net closed loop on the same evaluation seeds (``--seed``, ``--episodes``), and with ``--variant``
also under one of the task's named scene changes. Checkpoints and runs go under ``--out``.

Prints one line per recipe (labelling s, training s, the step kept, held-out accuracy, successes) and
the ratio of the two times. Exit 2 with one line on bad input.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]

#: The shorter recipe measured against the default (docs/training.md has its figures).
SHORT = {"steps": 800, "eval_every": 100, "patience": 3, "val_stride": 4}


def recipe(name: str, scene: Path, demos: Path, out: Path, threads: int, args: argparse.Namespace) -> dict[str, Any]:
    from hsim.demos.train import TrainRequest, train_from_demos
    from hsim.loop import RunConfig, run_episodes
    from perception.learning.task_train_config import TaskTrainConfig

    config = TaskTrainConfig(num_threads=threads, progress=not args.json)
    if name == "short":
        config = replace(config, **{**SHORT, **json.loads(args.short or "{}")})
    if args.steps is not None:  # a quick check of the script, not a measurement
        config = replace(config, steps=args.steps, eval_every=min(config.eval_every, args.steps))
    checkpoint = out / f"{name}.seanet.pt"
    checkpoint.unlink(missing_ok=True)
    t0 = time.perf_counter()
    report = train_from_demos(TrainRequest(scene=scene, demos=demos, out=checkpoint, workers=args.workers,
                                           max_demos=args.max_demos), config, progress=not args.json)
    total_s = time.perf_counter() - t0
    row: dict[str, Any] = {"recipe": name, "labelling_s": report["labelling_s"], "training_s": report["training_s"],
                           "total_s": round(total_s, 1), "best_step": report["best_step"],
                           "stopped_at_step": report.get("stopped_at_step", 0),
                           "val_overall_strict": {k: round(v["overall_strict"], 4)
                                                  for k, v in report["val_metrics_by_set"].items()}}
    if args.episodes:
        summary = run_episodes(RunConfig(scene=scene, perception="seanet", checkpoint=checkpoint,
                                         episodes=args.episodes, seed=args.seed, workers=args.workers,
                                         out_dir=out / f"run_{name}", log=False), progress=not args.json)
        row.update(successes=summary["successes"], episodes=summary["episodes"],
                   failures_by_kind=summary["failures_by_kind"])
    if args.episodes and args.variant:
        from hsim.tools.robustness import RobustnessRequest, run_robustness

        rob = run_robustness(RobustnessRequest(scene=scene, checkpoint=checkpoint, episodes=args.episodes,
                                               seed=args.seed, names=(args.variant,), out_dir=out / f"rob_{name}",
                                               workers=args.workers, oracle=False), progress=not args.json)
        row["variant"] = {"name": args.variant, "successes": rob["rows"][0]["seanet"]["successes"],
                          "failures_by_kind": rob["rows"][0]["seanet"]["failures_by_kind"]}
    return row


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scene", type=Path, default=REPO / "scenes" / "nut_assembly.xml")
    ap.add_argument("--demos", type=Path, required=True, help="a folder written by hsim collect")
    ap.add_argument("--out", type=Path, default=REPO / "runs" / "train_speed", help="checkpoints and runs")
    ap.add_argument("--threads", type=int, default=2, help="torch threads of both trainings (default 2)")
    ap.add_argument("--workers", type=int, default=2, help="render and evaluation processes (default 2)")
    ap.add_argument("--episodes", type=int, default=100, help="closed-loop episodes per recipe (0: none)")
    ap.add_argument("--seed", type=int, default=10000, help="first evaluation seed (default: %(default)s)")
    ap.add_argument("--skip-default", action="store_true", help="time the short recipe alone")
    ap.add_argument("--short", default=None, help='the short recipe\'s settings as JSON over SHORT, e.g. \'{"steps": 600}\'')
    ap.add_argument("--variant", default=None, help="also run each checkpoint under this named scene change")
    ap.add_argument("--max-demos", type=int, default=None, help="use only the first N demonstrations")
    ap.add_argument("--steps", type=int, default=None, help="override both recipes' steps (a quick check of the script)")
    ap.add_argument("--json", action="store_true", help="print the figures as JSON")
    args = ap.parse_args(argv)
    for path, what in ((args.scene, "scene"), (args.demos / "summary.json", "demonstration folder's summary")):
        if not path.is_file():
            print(f"train_speed: error: no {what} at {path}", file=sys.stderr)
            return 2
    args.out.mkdir(parents=True, exist_ok=True)
    from hsim.errors import HsimError

    rows = []
    try:
        for name in (("short",) if args.skip_default else ("default", "short")):
            rows.append(recipe(name, args.scene, args.demos, args.out, args.threads, args))
    except HsimError as exc:
        print(f"train_speed: error: {exc}", file=sys.stderr)
        return 2
    out = {"scene": str(args.scene), "demos": str(args.demos), "threads": args.threads, "seeds":
           [args.seed, args.seed + args.episodes - 1] if args.episodes else None, "recipes": rows}
    if len(rows) == 2:
        out["total_ratio_default_over_short"] = round(rows[0]["total_s"] / rows[1]["total_s"], 2)
    if args.json:
        print(json.dumps(out, indent=1))
        return 0
    for r in rows:
        score = " ".join(f"{k} {100 * v:.1f}%" for k, v in r["val_overall_strict"].items())
        succ = f"  closed loop {r['successes']}/{r['episodes']}" if "successes" in r else ""
        if "variant" in r:
            succ += f", {r['variant']['name']} {r['variant']['successes']}/{r['episodes']}"
        print(f"{r['recipe']:<9} labelling {r['labelling_s']:6.1f} s  training {r['training_s']:7.1f} s  "
              f"step kept {r['best_step']}  held out at 2 px: {score}{succ}")
    if "total_ratio_default_over_short" in out:
        print(f"default / short, labelling + training: {out['total_ratio_default_over_short']}x")
    return 0


if __name__ == "__main__":
    sys.exit(main())
