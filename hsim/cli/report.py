"""``hsim report RUN_DIR``: one self-contained HTML page of a run (flags from :class:`hsim.tools.report.ReportRequest`)."""

from __future__ import annotations

import argparse
import json
import sys

from hsim.cli.args import add_config_arguments, add_json_flag, config_from_args
from hsim.tools.report import ReportRequest

HELP = "write one self-contained HTML report of a run folder"


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "report", help=HELP,
        description="One HTML file, images inlined: the success rate with its 95%% Wilson interval, failures by "
        "kind, the per-decision latency distribution, and for each failed episode its last decision frame with the "
        "chosen pixels and the ground truth drawn on it and the hsim inspect command that opens it; a robustness or "
        "data-efficiency table and plot where the folder holds one.",
    )
    add_config_arguments(p, ReportRequest)
    add_json_flag(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from hsim.tools.report import build_report

    info = build_report(config_from_args(ReportRequest, args))
    if args.json:
        sys.stdout.write(json.dumps(info, indent=2) + "\n")
    else:
        print(f"report: {info['path']} ({info['episodes']} episodes, {len(info['failed_seeds'])} failed, "
              f"{info['bytes'] // 1024} KiB, {info['seconds']:.1f} s)")
    return 0
