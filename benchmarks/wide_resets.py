"""Nut assembly at MimicGen's wide resets (D1, D2), and MimicGen's Square (D0-D2): the oracle and SEA Net,
over accepted and all samples.

For each wide-reset scene and perception, one run of N episodes on evaluation seeds
(from 10000; the demonstrations used seeds 0-49), through :func:`hsim.loop.run_episodes`
like ``hsim run``. A sample the arm cannot do is rejected and not run (:mod:`hsim.actions.reach`);
the figures are success over the accepted samples and over all samples, each with its 95%
Wilson interval, the rejection rate (no pick, straight down or leaning, that its place can follow)
and the share of placement draws redrawn for an overlap. Writes ``OUT/wide_resets.json`` and
``wide_resets.md`` (default OUT: docs/results), beside the published one-nut anchors, and
prints the table.

    python benchmarks/wide_resets.py                              # 100 seeds per cell, 10 cells (~30 min on 2 cores)
    python benchmarks/wide_resets.py --levels Square_D0 Square_D1 Square_D2 --update   # MimicGen's Square only
    python benchmarks/wide_resets.py --episodes 10 --out runs/wide_smoke
    python benchmarks/wide_resets.py --levels D2 --perceptions seanet --update   # add or redo cells

With ``--update`` the cells run now replace those of the same reset, perception and number of
demonstrations in ``OUT/wide_resets.json`` and the others are kept (each cell records its own seeds
and checkpoint).

Data efficiency: ``--checkpoint`` evaluates SEA Net from another checkpoint, say one trained by the
default command on the first N demonstrations (``hsim train SCENE --demos DIR --max-demos N --out
runs/de_d2_N.pt``); its cell is listed by its number of demonstrations (from the checkpoint's own
record) in the data-efficiency table, beside the default checkpoint's:

    python benchmarks/wide_resets.py --levels D2 --perceptions seanet --checkpoint runs/de_d2_10.pt --update
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
SCENES = {"D1": REPO / "scenes" / "nut_assembly_d1.xml", "D2": REPO / "scenes" / "nut_assembly_d2.xml",
          # MimicGen's own one-nut Square task at its three resets (checkpoints from 10 demonstrations)
          "Square_D0": REPO / "scenes" / "square_d0.xml", "Square_D1": REPO / "scenes" / "square_d1.xml",
          "Square_D2": REPO / "scenes" / "square_d2.xml"}

# Published figures on MimicGen's one-nut Square task (theirs is a different, easier task: one nut, one peg).
ANCHORS = [
    ("BC-RNN (image), 1000 MimicGen-generated demonstrations", "Mandlekar et al. 2023 (MimicGen)", "~73%", "~49%"),
    ("EquiDiff (voxels), 100 / 1000 generated demonstrations", "Wang et al. 2024 (EquiDiff)", "-", "~39% / ~63%"),
    ("SkillGen (learned points + motion planning)", "Garrett et al. 2024 (SkillGen)", "-", "~94%"),
]


def run_folder(level: str, perception: str, checkpoint: Path | None) -> str:
    """A cell's run folder name in ``--runs``: ``D2_seanet``, or ``D2_seanet_<checkpoint stem>``."""
    return f"{level}_{perception}" + ("" if checkpoint is None or perception != "seanet" else f"_{checkpoint.stem}")


def run_cell(level: str, perception: str, args: argparse.Namespace) -> dict[str, Any]:
    """One reset and perception: ``--episodes`` seeds from ``--seed``, its figures."""
    from hsim.loop import RunConfig, run_episodes

    checkpoint = args.checkpoint if perception == "seanet" else None
    config = RunConfig(scene=SCENES[level], perception=perception, episodes=args.episodes, seed=args.seed,
                       checkpoint=checkpoint, out_dir=args.runs / run_folder(level, perception, checkpoint),
                       workers=args.workers, log=False, overwrite=True)
    t0 = time.perf_counter()
    s = run_episodes(config, progress=True)
    return {**cell_from_summary(level, perception, s), "wall_s": round(time.perf_counter() - t0, 1)}


def demonstrations(level: str, checkpoint: str | None) -> int:
    """How many demonstrations trained a checkpoint (the scene's default when None), from its own record."""
    from perception.learning.training import load_checkpoint

    path = Path(checkpoint) if checkpoint else SCENES[level].with_suffix(".seanet.pt")
    meta = load_checkpoint(path if path.is_absolute() else REPO / path)[1]
    return len(meta["train_seeds"]) + len(meta["val_seeds"])


def cell_key(c: dict[str, Any]) -> tuple:
    """What a cell measures: reset, perception and (SEA Net) demonstrations and checkpoint."""
    return c["level"], c["perception"], c.get("demonstrations"), c["checkpoint"]


def rejection_reason(why: str) -> str:
    """A rejected sample's reason in a few words: what stopped the hand straight down (and no lean did
    better; :func:`controllers.pick_choice.choose_pick` lists every lean's reason)."""
    first = why.split("straight down:", 1)[-1].split(";", 1)[0]
    if "hit" in first or "collision-free" in first:
        return "grasp blocked by a peg"
    if "no place" in first:
        return "place out of reach"
    return "grasp out of reach"


def cell_from_summary(level: str, perception: str, s: dict[str, Any]) -> dict[str, Any]:
    """A cell's figures from its run's summary.json."""
    from hsim.tools.evaluation import rate

    eps = s["episodes_list"]
    accepted = [e for e in eps if e.get("accepted", True)]
    reasons: dict[str, int] = {}
    for e in eps:
        if not e.get("accepted", True):
            key = rejection_reason(e["failure"] or "")
            reasons[key] = reasons.get(key, 0) + 1
    failures = {}
    for e in accepted:
        if not e["success"]:
            failures[e["failure_kind"]] = failures.get(e["failure_kind"], 0) + 1
    return {"level": level, "perception": perception, "checkpoint": s["checkpoint"], "seeds": s["seeds"],
            "demonstrations": demonstrations(level, s["checkpoint"]) if perception == "seanet" else None,
            "all_samples": rate(s["successes"], len(eps)),
            "accepted": rate(sum(int(e["success"]) for e in accepted), len(accepted)),
            "rejected_unreachable": len(eps) - len(accepted),
            "rejection_rate": (len(eps) - len(accepted)) / len(eps) if eps else None,
            "rejections_by_reason": reasons,
            "overlap_redraw_rate": s.get("overlap_redraw_rate"),
            "failures_of_accepted": failures,
            "failed_seeds": [[e["seed"], e["failure"]] for e in accepted if not e["success"]],
            "rejected_seeds": [[e["seed"], e["failure"]] for e in eps if not e.get("accepted", True)]}


def markdown(cells: list[dict[str, Any]], args: argparse.Namespace) -> str:
    from hsim.tools.evaluation import format_rate

    lines = [
        "# Nut assembly at MimicGen's wide resets (D1, D2), and MimicGen's Square (D0, D1, D2)",
        "",
        "D1 and D2 are two-nut tasks of our own; `Square_D0` .. `Square_D2` are MimicGen's one-nut Square "
        "(`scenes/square_d*.xml`, [../tasks/square.md](../tasks/square.md)), whose SEA Net checkpoints were "
        "trained from 10 demonstrations each. The anchors at the end are on Square.",
        "",
        "`python benchmarks/wide_resets.py`: each cell's seeds are listed in `wide_resets.json` (from 10000; no "
        "demonstration used them), 2 workers, the 2-core machine. "
        "D1, D2: two nuts and two pegs (robosuite's NutAssembly), MimicGen's `Square_D1` / `Square_D2` ranges, "
        "pegs moved and (D2) turned. A sample is rejected and not run when an object has no pick (straight "
        "down, or leaning about the closing axis) with IK solutions and the open hand clear of the pegs from "
        "which its place solves too (`hsim/actions/reach.py`); the reason given is what stopped the hand straight "
        "down, no lean doing better. Success is given over the accepted samples and over all of them, "
        "with 95% Wilson intervals.",
        "",
        "| reset | perception | success, accepted samples | success, all samples | rejected | "
        "why rejected | overlap redraws | failures (accepted) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for c in (c for c in cells if c["checkpoint"] is None):
        fails = ", ".join(f"{k} {v}" for k, v in sorted(c["failures_of_accepted"].items())) or "none"
        why = "; ".join(f"{k} {v}" for k, v in sorted(c.get("rejections_by_reason", {}).items())) or "-"
        lines.append(f"| {c['level']} | {c['perception']} | {format_rate(c['accepted'])} | "
                     f"{format_rate(c['all_samples'])} | {c['rejected_unreachable']}/{c['all_samples']['episodes']} "
                     f"({100 * c['rejection_rate']:.0f}%) | {why} | {100 * (c['overlap_redraw_rate'] or 0):.0f}% "
                     f"of draws | {fails} |")
    efficiency = sorted((c for c in cells if c["perception"] == "seanet"),
                        key=lambda c: (c["level"], c["demonstrations"], c["checkpoint"] is None))
    if efficiency:
        lines += ["", "## Data efficiency: SEA Net from N demonstrations", "",
                  "The default command on the first N successful demonstrations of the default collection "
                  "(`hsim collect SCENE --episodes 50 --seed 0`, then `hsim train SCENE --demos DIR --max-demos N`); "
                  "the largest N is the shipped default checkpoint. The same evaluation seeds as above.", "",
                  "| reset | demonstrations | checkpoint | success, accepted samples | success, all samples | "
                  "failures (accepted) |", "|---|---|---|---|---|---|"]
        for c in efficiency:
            fails = ", ".join(f"{k} {v}" for k, v in sorted(c["failures_of_accepted"].items())) or "none"
            lines.append(f"| {c['level']} | {c['demonstrations']} | "
                         f"{'the default' if c['checkpoint'] is None else '`' + Path(c['checkpoint']).name + '`'} | "
                         f"{format_rate(c['accepted'])} | {format_rate(c['all_samples'])} | {fails} |")
    rejected = [(c["level"], seed, why) for c in cells if c["checkpoint"] is None and c["perception"] == "oracle"
                for seed, why in c.get("rejected_seeds", [])]
    if rejected:
        lines += ["", "## The rejected samples", "",
                  "Each rejected seed (the oracle's cells; SEA Net's reject the same seeds, on the same check) and "
                  "what each pick tried hit, as `summary.json` records it (cells recorded before 2026-12-25 "
                  "did not keep them):", ""]
        lines += [f"- {level} seed {seed}: {why}" for level, seed, why in rejected]
    lines += ["", "Published anchors, **on the one-nut Square task** (one nut, one peg; human or generated "
              "demonstrations as named), as the issue quotes them:", "",
              "| method | source | D1 | D2 |", "|---|---|---|---|"]
    lines += [f"| {m} | {src} | {d1} | {d2} |" for m, src, d1, d2 in ANCHORS]
    lines.append("")
    return "\n".join(lines)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--episodes", type=int, default=100, help="seeds per cell (default 100)")
    ap.add_argument("--seed", type=int, default=10000, help="first seed (evaluation seeds start at 10000)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--levels", nargs="+", default=list(SCENES), choices=list(SCENES))
    ap.add_argument("--perceptions", nargs="+", default=["oracle", "seanet"], choices=["oracle", "seanet"])
    ap.add_argument("--out", type=Path, default=REPO / "docs" / "results", help="where wide_resets.json/.md go")
    ap.add_argument("--runs", type=Path, default=REPO / "runs" / "wide_resets", help="the cells' run folders")
    ap.add_argument("--checkpoint", type=Path, default=None,
                    help="SEA Net cells from this checkpoint instead of the scene's default (a data-efficiency "
                         "point, listed by its number of demonstrations)")
    ap.add_argument("--update", action="store_true", help="keep the other cells of OUT/wide_resets.json")
    ap.add_argument("--from-runs", action="store_true",
                    help="run nothing: the cells from the summary.json files already in --runs")
    args = ap.parse_args()
    sys.path.insert(0, str(REPO))
    if args.from_runs:
        folders = [(level, p, args.runs / run_folder(level, p, args.checkpoint))
                   for level in args.levels for p in args.perceptions]
        cells = [cell_from_summary(level, p, json.loads((f / "summary.json").read_text()))
                 for level, p, f in folders if (f / "summary.json").is_file()]
    else:
        cells = [run_cell(level, p, args) for level in args.levels for p in args.perceptions]
    if args.update and (args.out / "wide_resets.json").is_file():
        done = {cell_key(c) for c in cells}
        kept = json.loads((args.out / "wide_resets.json").read_text())["cells"]
        for c in kept:  # cells written before they recorded their demonstrations
            if "demonstrations" not in c:  # (not setdefault: it would read every checkpoint, kept or not)
                c["demonstrations"] = demonstrations(c["level"], c["checkpoint"]) if c["perception"] == "seanet" else None
        kept = [c for c in kept if cell_key(c) not in done]
        order = {(lv, p): i for i, (lv, p) in enumerate((lv, p) for lv in SCENES for p in ("oracle", "seanet"))}
        cells = sorted(kept + cells, key=lambda c: order.get((c["level"], c["perception"]), 99))
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "wide_resets.json").write_text(json.dumps({"episodes": args.episodes, "seed": args.seed,
                                                            "cells": cells}, indent=2))
    md = markdown(cells, args)
    (args.out / "wide_resets.md").write_text(md)
    print(md)
    return 0


if __name__ == "__main__":
    sys.exit(main())
