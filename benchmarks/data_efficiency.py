"""Closed-loop success against the number of demonstrations: SEA Net, the Transporter baseline, the oracle.

For each N, the default recipe on the first N demonstrations of one folder
(``hsim train SCENE --demos DIR --max-demos N``, plus ``--model transporter``
for the baseline), then ``hsim run`` on the evaluation seeds (default
10000-10099, which no demonstration used); the oracle once on the same seeds.
Writes ``OUT/data_efficiency.json``, ``.md`` and ``.png`` (95% Wilson
intervals). Checkpoints and runs are cached in ``--work``: an interrupted study
goes on where it stopped.

    python -m hsim collect scenes/nut_assembly.xml --episodes 50 --seed 0 --out runs/demos50
    python benchmarks/data_efficiency.py --demos runs/demos50 --out docs/results
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def _run(cmd: list[str]) -> None:
    print("$", " ".join(cmd), flush=True)
    subprocess.run(cmd, check=True, cwd=REPO)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scene", type=Path, default=REPO / "scenes" / "nut_assembly.xml")
    ap.add_argument("--demos", type=Path, required=True, help="a folder written by hsim collect (seeds < 10000)")
    ap.add_argument("--counts", type=int, nargs="+", default=[1, 5, 10, 25, 50])
    ap.add_argument("--models", nargs="+", default=["sea_net", "transporter"], choices=["sea_net", "transporter"])
    ap.add_argument("--episodes", type=int, default=100)
    ap.add_argument("--seed", type=int, default=10000)
    ap.add_argument("--variant", default=None, help="also evaluate every checkpoint on this robustness variant")
    ap.add_argument("--work", type=Path, default=REPO / "runs" / "data_efficiency")
    ap.add_argument("--out", type=Path, default=REPO / "docs" / "results")
    args = ap.parse_args()

    from hsim.tools.evaluation import format_rate, summary_rate
    from hsim.tools.plots import curves

    hsim = [sys.executable, "-m", "hsim"]
    common = ["--episodes", str(args.episodes), "--seed", str(args.seed), "--workers", "2", "--no-log"]
    settings = [None] + ([args.variant] if args.variant else [])

    def evaluate(name: str, extra: list[str], setting: str | None) -> dict:
        out = args.work / (name + ("" if setting is None else f"_{setting}"))
        if not (out / "summary.json").is_file() or json.loads((out / "summary.json").read_text())["interrupted"]:
            resume = ["--resume"] if (out / "summary.json").is_file() else []  # finish an interrupted run
            _run(hsim + ["run", str(args.scene), *extra, *common, "--out", str(out), *resume]
                 + ([] if setting is None else ["--variant", setting]))
        return json.loads((out / "summary.json").read_text())

    results: dict = {"scene": str(args.scene), "demos": str(args.demos), "counts": args.counts,
                     "seeds": [args.seed, args.seed + args.episodes - 1], "rows": {}}
    for setting in settings:
        key = setting or "default"
        rows = results["rows"].setdefault(key, {})
        rows["oracle"] = summary_rate(evaluate("oracle", ["--perception", "oracle"], setting))
        for model in args.models:
            perception = "seanet" if model == "sea_net" else "transporter"
            for n in args.counts:
                ckpt = args.work / f"{model}_{n}.pt"
                if not ckpt.is_file():
                    _run(hsim + ["train", str(args.scene), "--demos", str(args.demos), "--max-demos", str(n),
                                 "--model", model, "--out", str(ckpt)])
                s = evaluate(f"{model}_{n}", ["--perception", perception, "--checkpoint", str(ckpt)], setting)
                rows.setdefault(model, {})[str(n)] = {**summary_rate(s), "failures_by_kind": s["failures_by_kind"]}
                print(f"{key}: {model} from {n} demonstrations: {format_rate(rows[model][str(n)])}", flush=True)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "data_efficiency.json").write_text(json.dumps(results, indent=2))
    lines = [f"Closed-loop success against demonstrations on `{args.scene.name}`, seeds "
             f"{results['seeds'][0]}-{results['seeds'][1]} (95% Wilson intervals); the first N demonstrations of "
             f"`{args.demos}` with the default recipe (`hsim train --max-demos N`).", ""]
    for key, rows in results["rows"].items():
        lines += [f"### {key}", "", "| demonstrations | " + " | ".join(args.models) + " | oracle |",
                  "|---|" + "---|" * (len(args.models) + 1)]
        for n in args.counts:
            lines.append(f"| {n} | " + " | ".join(format_rate(rows[m][str(n)]) for m in args.models)
                         + f" | {format_rate(rows['oracle'])} |")
        lines.append("")
        series = {m: [rows[m][str(n)] for n in args.counts] for m in args.models}
        series["oracle"] = [rows["oracle"]] * len(args.counts)
        curves(args.out / f"data_efficiency_{key}.png", args.counts, series,
               f"nut assembly ({key}): success against demonstrations", "demonstrations (log scale)")
    (args.out / "data_efficiency.md").write_text("\n".join(lines))
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
