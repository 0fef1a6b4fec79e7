"""The command-line interface: ``python -m hsim VERB ...``.

``VERBS`` is the one table of verbs: each is a module of this package with
``HELP``, ``add_parser(sub)`` (its flags derived from its config dataclasses,
:mod:`hsim.cli.args`) and ``run(args)``, which calls one importable function.
The modules are imported here, statically: a verb that fails to import is an
error, never a silent omission. Heavy imports (torch, the loop) happen inside
``run``. Every :class:`~hsim.errors.HsimError` becomes one line on stderr and
exit code 2.
"""

from __future__ import annotations

import argparse
import sys
from types import ModuleType

from hsim.cli import calibrate, collect, export, inspect, report, robustness, run, scene, study, train
from hsim.errors import HsimError

VERBS: dict[str, ModuleType] = {
    "scene": scene,
    "calibrate": calibrate,
    "run": run,
    "inspect": inspect,
    "report": report,
    "collect": collect,
    "train": train,
    "export": export,
    "robustness": robustness,
    "study": study,
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="hsim",
        description="hsim: closed-loop vision-guided manipulation in MuJoCo. SEA Net perception picks the next "
        "sub-task and its keypoints as pixels; calibrated back-projection makes them 3D targets; mink IK + ruckig "
        "trajectories drive a Panda arm; episodes log to MCAP.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for module in VERBS.values():
        module.add_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except HsimError as exc:
        sys.stderr.write(f"hsim {args.command}: error: {exc}\n")
        return 2
    except KeyboardInterrupt as exc:  # (a SignalInterrupt or a RunInterrupted names its signal)
        reason = getattr(exc, "reason", None)
        sys.stderr.write(f"hsim {args.command}: interrupted" + (f" ({reason})" if reason else "") + "\n")
        return 130


__all__ = ["VERBS", "build_parser", "main"]
