"""``hsim study``: reproduce the thesis's synthetic studies (flags from :class:`StudyRequest`)."""

from __future__ import annotations

import argparse
import json
import sys
from contextlib import ExitStack
from dataclasses import dataclass, field
from pathlib import Path

from hsim.cli.args import add_config_arguments, add_json_flag, config_from_args
from hsim.errors import StudyError
from perception.networks.models import MODELS as PERCEPTION_MODELS
from hsim.cli.args import add_ray_arguments, ray_config_from_args
from hsim.loop.ray_cluster import RayConfig

HELP = "train and test SEA Net and its baselines on the thesis's synthetic studies"
DATASETS = ("dual-target", "sequential", "simplified-sequential")
MODELS = tuple(PERCEPTION_MODELS)


@dataclass(frozen=True)
class StudyRequest:
    """One study to run (see perception.studies.study.run_study).

    Attributes:
        dataset: the thesis's synthetic dataset.
        preset: cpu: sized for a 2-core CPU; thesis: the paper's settings.
        models: models to run (default: all).
        out: report folder.
        variant: train an ablation instead of the preset: one-hot = the paper's one-hot targets on the
            300-step schedule; the preset's report shows it beside the preset's cells.
        report_only: train nothing: rewrite the report from the cells already cached.
        progress: progress bars.
        device: where the cells train and test: auto (CUDA when present), cpu or cuda; with --ray a cell
            gets a GPU only from --ray-gpus-per-worker.
        ray: train and test the cells as Ray tasks, one CPU each (``--ray [ADDRESS]``; a local instance gets
            every CPU of this machine); the figures are those of a local run.
    """

    dataset: str = field(metadata={"positional": True, "choices": DATASETS})
    preset: str = field(default="cpu", metadata={"choices": ("cpu", "thesis")})
    models: tuple[str, ...] | None = field(default=None, metadata={"choices": MODELS})
    out: Path = Path("docs/results")
    variant: str | None = field(default=None, metadata={"choices": ("one-hot",)})
    report_only: bool = False
    progress: bool = True
    device: str = field(default="auto", metadata={"choices": ("auto", "cpu", "cuda")})
    ray: RayConfig | None = None


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("study", help=HELP,
                       description="Train and test every model on the thesis's protocol and write its tables "
                                   "(markdown, beside the thesis's numbers) and box plots.")
    add_config_arguments(p, StudyRequest)
    add_ray_arguments(p)
    add_json_flag(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    req = config_from_args(StudyRequest, args, ray=ray_config_from_args(args))
    try:
        from perception.studies.study import CellExecution, run_study
    except ImportError as exc:
        raise StudyError(f"the study needs torch and opencv ({exc}); install the package's dependencies") from exc
    command = "python -m hsim study " + " ".join(sys.argv[2:]) if len(sys.argv) > 2 else None
    try:
        with ExitStack() as stack:
            cell_map = None
            if req.ray is not None:
                from hsim.loop.config import available_cpus
                from hsim.loop.ray_tasks import ray_map

                cell_map = stack.enter_context(ray_map(req.ray, num_cpus=available_cpus()))
            execution = CellExecution(train=not req.report_only, progress=req.progress, cell_map=cell_map,
                                      device=req.device if req.ray is None or req.ray.gpus_per_worker else "cpu")
            result = run_study(req.dataset, req.preset, req.out,
                               models=None if req.models is None else list(req.models), command=command,
                               variant=req.variant, execution=execution)
    except ValueError as exc:
        raise StudyError(str(exc)) from exc
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        print(f"{req.dataset} ({req.preset}{', ' + req.variant if req.variant else ''}): report {result['report']}")
        for c in result["cells"]:
            m = c["metrics"]
            print(f"  {c['model']:<12} stage {c['stage']}: {100 * m['overall_strict']:5.1f} % @2px, "
                  f"{100 * m['overall_lenient']:5.1f} % @20px")
    return 0
