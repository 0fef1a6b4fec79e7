"""``python -m hsim study``: reproduce the thesis's synthetic studies (thin; see perception.study)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from hsim.errors import StudyError

DATASETS = ("dual-target", "sequential", "simplified-sequential")
MODELS = ("sea_net", "transporter", "regression", "yolo")


def add_parser(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = sub.add_parser("study", help="train and test SEA Net and its baselines on the thesis's synthetic studies",
                       description="Train and test every model on the thesis's protocol and write its tables "
                                   "(markdown, beside the thesis's numbers) and box plots.")
    p.add_argument("dataset", choices=DATASETS)
    p.add_argument("--preset", choices=("cpu", "thesis"), default="cpu",
                   help="cpu: sized for a 2-core CPU; thesis: the paper's settings (default: cpu)")
    p.add_argument("--models", nargs="+", choices=MODELS, default=None, help="models to run (default: all)")
    p.add_argument("--out", type=Path, default=Path("docs/results"), help="report folder (default: docs/results)")
    p.add_argument("--json", action="store_true", help="print the results as JSON")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.add_argument("--variant", choices=("one-hot",), default=None,
                   help="train an ablation instead of the preset: one-hot = the paper's one-hot targets on the "
                   "300-step schedule; the preset's report shows it beside the preset's cells")
    p.add_argument("--report-only", action="store_true",
                   help="train nothing: rewrite the report from the cells already cached")
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    try:
        from perception.study import run_study
    except ImportError as exc:
        raise StudyError(f"the study needs torch and opencv ({exc}); install the package's dependencies") from exc
    command = "python -m hsim study " + " ".join(sys.argv[2:]) if len(sys.argv) > 2 else None
    try:
        result = run_study(args.dataset, args.preset, args.out, models=args.models,
                           progress=not args.no_progress, command=command, train=not args.report_only,
                           variant=args.variant)
    except ValueError as exc:
        raise StudyError(str(exc)) from exc
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        print(f"{args.dataset} ({args.preset}{', ' + args.variant if args.variant else ''}): "
              f"report {result['report']}")
        for c in result["cells"]:
            m = c["metrics"]
            print(f"  {c['model']:<12} stage {c['stage']}: {100 * m['overall_strict']:5.1f} % @2px, "
                  f"{100 * m['overall_lenient']:5.1f} % @20px")
    return 0
