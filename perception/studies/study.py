"""The thesis's studies (sections 4.2, 6.2 and 6.4), reproduced: train, test, tabulate.

``run_study(dataset, preset, out_dir)`` trains and tests every model on the
thesis's protocol and writes markdown tables beside the thesis's numbers plus
box-plot PNGs under ``out_dir``:

* ``dual-target``: 1000 training images used in stages of 10/30/50/70/90 %,
  500 test images; SEA Net, the regression model and the YOLO-like detector
  at every stage (Tables 6.3-6.5), SEA Net's stage 5 as Table 6.1's Dual
  Target row, and the Transporter pick net (section 4.2) with the paired test
  of Fig. 4.2: pairs of images that differ only in the cue shape; the
  "same target" rate is the fraction of pairs where a model picks the same
  object in both images of a pair (a model that ignores the cue scores 100 %,
  a perfect one 0 %).
* ``sequential``: 200 demonstrations of 18 frames, tested on 10; SEA Net
  (Table 6.1's Sequential row, plus per-head accuracies).
* ``simplified-sequential``: 100 demonstrations of 10 frames (1000 images) in
  the same stages, 500 test images; Tables 6.6-6.8.

Each (model, stage) cell's result is cached as JSON under
``runs/study_cache/<dataset>/<preset>/`` keyed by a hash of its settings, so
an interrupted study resumes where it stopped.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import platform
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from perception.networks.models import MODELS as MODEL_SPECS
from perception.networks.models import THESIS_MODEL, model_spec

#: A map that runs cells wherever it likes: ``cell_map(run_cell, calls, **kwargs)`` yields each result as it finishes.
CellMap = Callable[..., Iterator[dict]]

DATASETS = ("dual-target", "sequential", "simplified-sequential")
MODELS = tuple(MODEL_SPECS)  # the thesis's models, in its order
STAGE_FRACTIONS = (0.1, 0.3, 0.5, 0.7, 0.9)
CACHE_DIR = Path("runs/study_cache")
DATA_SEED = 20240501

# The thesis's own numbers, percent.
THESIS = {
    "6.1": {"dual-target": (100.0, 100.0, 100.0), "sequential": (86.2, 64.0, 85.0)},  # class, 2 px, 20 px
    "6.3": {"regression": (0, 0.2, 1.2, 1.2, 2.6), "yolo": (14, 10.6, 18.4, 10.8, 21.6),
            "sea_net": (18, 53.2, 92.2, 100, 100)},
    "6.4": {"regression": (4.8, 6.6, 39.6, 40.6, 42.6), "yolo": (100, 100, 100, 100, 100),
            "sea_net": (86.4, 90.8, 100, 100, 100)},
    "6.5": [(100, 22.2, 18.8, 18), (99.8, 60.8, 42.8, 53.2), (100, 96.6, 85.2, 92.2), (100, 100, 100, 100),
            (100, 100, 100, 100)],  # class, head 1, head 2, overall (2 px)
    "6.6": {"regression": (0, 1, 1, 4, 6), "yolo": (14, 12, 17.4, 14.8, 22.3), "sea_net": (15, 26, 31, 35, 70)},
    "6.7": {"regression": (7, 40, 49, 54, 78), "yolo": (100, 100, 100, 100, 100), "sea_net": (59, 62, 71, 80, 87)},
    "6.8": [(98, 55, 14), (98, 63, 20), (99, 61, 38), (100, 58, 57), (100, 70, 97)],  # class, head 1, head 2
}
MODEL_TITLES = {kind: spec.title for kind, spec in MODEL_SPECS.items()}


@dataclass(frozen=True)
class StudyPreset:
    """Training settings shared by every cell of a study.

    Attributes:
        name: "cpu" or "thesis".
        input_hw: model input size; images are resized from 224x224 and every
            metric is computed back in 224x224 pixel coordinates.
        width: hourglass / encoder width multiplier; regression_width for ResNet-50.
        epochs, min_steps, max_steps, batch_size, lr, cosine: see TrainConfig.
        target_sigma_px: None = one-hot pixel targets (the thesis) else Gaussian.
        subpixel_radius: None = integer argmax (the thesis) else soft-argmax radius.
        shift_px: translation augmentation (0 = off, the thesis).
        num_threads, channels_last: CPU execution settings.
        pooling: SEA Net head pooling.
        heatmap_steps: when > 0, the steps of the heatmap models (SEA Net and
            the Transporter pick net) in place of min_steps / max_steps; the
            regression and YOLO baselines keep min_steps / max_steps.
        sequential_steps: when > 0, SEA Net's steps on the Sequential dataset.
    """

    name: str
    input_hw: tuple[int, int]
    width: float
    regression_width: float
    epochs: int
    min_steps: int
    max_steps: int
    batch_size: int
    lr: float
    cosine: bool
    target_sigma_px: float | None
    subpixel_radius: int | None
    shift_px: int
    num_threads: int | None
    channels_last: bool
    pooling: str = "avg"
    transporter_all_stages: bool = True
    sequential_steps: int = 0
    head_lr_scale: float = 1.0
    head_norm: bool = False
    heatmap_steps: int = 0

    def __post_init__(self) -> None:
        if self.name not in PRESETS_NAMES:
            raise ValueError(f"preset name must be one of {PRESETS_NAMES}, got {self.name!r}")


PRESETS_NAMES = ("cpu", "thesis")


def preset(name: str) -> StudyPreset:
    """The named preset. thesis: 224x224, full width, 75 epochs, Adam 1e-4, one-hot, argmax."""
    if name == "thesis":
        return StudyPreset("thesis", (224, 224), 1.0, 1.0, 75, 0, 0, 8, 1e-4, False, None, None, 0, None, True)
    if name == "cpu":
        return StudyPreset("cpu", (112, 112), 0.25, 0.25, 1, 300, 300, 8, 1e-3, True, 1.0, 1, 0, 1, True,
                           pooling="avg", transporter_all_stages=False, sequential_steps=600,
                           head_norm=True, heatmap_steps=1200)
    raise ValueError(f"unknown preset {name!r}; choose one of {PRESETS_NAMES}")


# The preset's departures from the paper, switched back off. Their cells are cached beside the preset's
# and shown in its report as an ablation; run one with run_study(..., variant=name).
VARIANTS = {
    "one-hot": "SEA Net with the paper's one-hot targets on the 300-step schedule (the preset before Gaussian "
               "targets and 1200 steps)",
}


def variant_preset(p: StudyPreset, variant: str) -> StudyPreset:
    """The preset p with one of VARIANTS applied."""
    if variant == "one-hot":
        return dataclasses.replace(p, target_sigma_px=None, heatmap_steps=0)
    raise ValueError(f"unknown variant {variant!r}; choose one of {tuple(VARIANTS)}")


def _datasets(dataset: str):
    from perception.data import synthetic
    if dataset == "dual-target":
        return synthetic.dual_target(1000, DATA_SEED), synthetic.dual_target(500, DATA_SEED + 1)
    if dataset == "sequential":
        return synthetic.sequential(200, DATA_SEED + 2), synthetic.sequential(10, DATA_SEED + 3)
    if dataset == "simplified-sequential":
        return synthetic.simplified_sequential(100, DATA_SEED + 4), synthetic.simplified_sequential(50, DATA_SEED + 5)
    raise ValueError(f"unknown dataset {dataset!r}; choose one of {DATASETS}")


def _stage_subset(train, fraction: float):
    """First fraction of the training data, by whole demonstrations when the set has them."""
    groups = train.groups
    if (groups >= 0).all() and len(np.unique(groups)) < len(groups):
        ids = np.unique(groups)
        keep = ids[: int(round(fraction * len(ids)))]
        return train.subset(np.nonzero(np.isin(groups, keep))[0])
    return train.subset(np.arange(int(round(fraction * len(train)))))


def _cells(dataset: str, models: list[str], p: StudyPreset) -> list[tuple[str, int]]:
    """(model, stage) pairs; stage 0 = the full training set (Table 6.1 / sequential)."""
    cells: list[tuple[str, int]] = []
    if dataset == "sequential":
        return [(m, 0) for m in models if MODEL_SPECS[m].sequential_study]
    for m in models:
        if not MODEL_SPECS[m].class_head:  # follows the order of the targets: only dual-target has one
            if dataset != "dual-target":
                continue
            stages = range(1, 6) if p.transporter_all_stages else [5]
        else:
            stages = range(1, 6)
        cells += [(m, s) for s in stages]
    return cells


def _build(model: str, k: int, p: StudyPreset):
    network, _config = model_spec(model).classes()
    return network.for_study(k, p)


HEATMAP_MODELS = tuple(kind for kind, spec in MODEL_SPECS.items() if spec.heatmap)
# preset fields that only the heatmap models read; the baselines' cells do not depend on them
_HEATMAP_ONLY_FIELDS = ("target_sigma_px", "subpixel_radius", "pooling", "transporter_all_stages",
                        "sequential_steps", "head_lr_scale", "head_norm", "heatmap_steps")


def _train_steps(dataset: str, model: str, p: StudyPreset) -> tuple[int, int]:
    """(min_steps, max_steps) of one model on one dataset under preset p."""
    if MODEL_SPECS[model].sequential_study and dataset == "sequential" and p.sequential_steps:
        return p.sequential_steps, p.sequential_steps
    if model in HEATMAP_MODELS and p.heatmap_steps:
        return p.heatmap_steps, p.heatmap_steps
    return p.min_steps, p.max_steps


def _cell_key(dataset: str, model: str, stage: int, p: StudyPreset) -> str:
    """Cache key of one cell: the dataset, model, stage and the settings that model reads."""
    settings = dataclasses.asdict(p)
    settings["min_steps"], settings["max_steps"] = _train_steps(dataset, model, p)
    if model not in HEATMAP_MODELS:
        for name in _HEATMAP_ONLY_FIELDS:
            settings.pop(name)
    blob = json.dumps({"dataset": dataset, "model": model, "stage": stage, "preset": settings,
                       "data_seed": DATA_SEED, "v": 3}, sort_keys=True)
    return hashlib.sha1(blob.encode()).hexdigest()[:12]


def _nearest_keypoint(pick_uv: np.ndarray, keypoints_uv: np.ndarray) -> np.ndarray:
    return np.linalg.norm(keypoints_uv - pick_uv[:, None], axis=-1).argmin(-1)


def _paired_test(model, p: StudyPreset) -> dict:
    """Fig. 4.2's test on 100 pairs that differ only in the cue (square vs circle)."""
    from perception.data import synthetic
    from perception.learning.training import predict_dataset
    pairs = synthetic.dual_target(200, DATA_SEED + 7, paired=True)
    pred = predict_dataset(model, pairs, p.input_hw)
    obj = _nearest_keypoint(pred.pick_uv.numpy(), pairs.keypoints_uv)
    same = float((obj[0::2] == obj[1::2]).mean())
    correct_object = float((obj == pairs.labels).mean())
    return {"pairs": len(pairs) // 2, "same_target_rate": same, "correct_object_rate": correct_object,
            "picks_pentagon_rate": float((obj == 0).mean())}


def run_cell(dataset: str, model_name: str, stage: int, p: StudyPreset, train, test, progress: bool = True,
             device: str = "cpu") -> dict:
    """Train one model on one stage's training subset and test it (on ``device``); returns a JSON-able dict."""
    import torch
    from perception.learning.training import TrainConfig, evaluate, train_model
    subset = train if stage == 0 else _stage_subset(train, STAGE_FRACTIONS[stage - 1])
    torch.manual_seed(stage)
    model = _build(model_name, train.num_keypoints, p)
    min_steps, max_steps = _train_steps(dataset, model_name, p)
    cfg = TrainConfig(epochs=p.epochs, min_steps=min_steps, max_steps=max_steps, batch_size=p.batch_size,
                      lr=p.lr, cosine=p.cosine, input_hw=p.input_hw, shift_px=p.shift_px,
                      num_threads=p.num_threads, channels_last=p.channels_last, seed=stage, progress=progress,
                      device=device)
    res = train_model(model, subset, cfg)
    t0 = time.perf_counter()
    metrics, pred = evaluate(model, test, p.input_hw)
    out = {"dataset": dataset, "model": model_name, "stage": stage, "train_images": len(subset),
           "test_images": len(test), "train_wall_s": res.wall_s, "test_wall_s": time.perf_counter() - t0,
           "steps": res.steps, "epochs": res.epochs, "losses": res.losses, "metrics": metrics.as_dict(),
           "object_accuracy": float((_nearest_keypoint(pred.pick_uv.numpy(), test.keypoints_uv)
                                     == test.labels).mean())}
    if model_name in HEATMAP_MODELS and p.subpixel_radius is not None:
        # the same weights read out with the paper's integer argmax (no sub-pixel refinement)
        cfg_subpixel = model.config
        model.config = dataclasses.replace(cfg_subpixel, subpixel_radius=None)
        out["metrics_argmax"] = {k: v for k, v in evaluate(model, test, p.input_hw)[0].as_dict().items()
                                 if k != "distances_px"}
        model.config = cfg_subpixel
    if dataset == "dual-target" and model_name in HEATMAP_MODELS:
        out["paired"] = _paired_test(model, p)
    return out


def _pct(x: float) -> str:
    return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{100 * x:.1f}"


def _row(name: str, values) -> str:
    return "| " + " | ".join([name] + [str(v) for v in values]) + " |"


def _stage_table(title: str, results: dict, models: list[str], key: str, thesis: dict) -> list[str]:
    lines = [f"### {title}", "", _row("model", [f"stage {s} ({int(f * 100)} %)" for s, f in
                                              zip(range(1, 6), STAGE_FRACTIONS)]),
             "|" + "---|" * 6]
    for m in models:
        if m in thesis:
            lines.append(_row(f"{MODEL_TITLES[m]} (thesis)", [f"{v:g}" for v in thesis[m]]))
        vals = [_pct(results[(m, s)]["metrics"][key]) if (m, s) in results else "not run" for s in range(1, 6)]
        lines.append(_row(f"**{MODEL_TITLES[m]} (hsim)**", vals))
    return lines + [""]


def _variant_lines(dataset: str, results: dict, variants: dict[str, dict]) -> list[str]:
    """An ablation table per variant with cached SEA Net cells: the variant beside the preset."""
    lines: list[str] = []
    stages = [0] if dataset == "sequential" else list(range(1, 6))
    for name, v_results in variants.items():
        if not any((THESIS_MODEL, s) in v_results for s in stages):
            continue
        lines += [f"### Ablation `{name}`: {VARIANTS[name]}", "",
                  f"Cells made by `python -m hsim study {dataset} --preset cpu --models sea_net --variant {name}`.", "",
                  _row("SEA Net", [("all data" if s == 0 else f"stage {s}") + f", {t}"
                                   for s in stages for t in ("2 px", "20 px")]),
                  "|" + "---|" * (1 + 2 * len(stages))]
        for title, res in ((f"variant `{name}`", v_results), ("this preset", results)):
            vals = []
            for s in stages:
                r = res.get((THESIS_MODEL, s))
                vals += ([_pct(r["metrics"]["overall_strict"]), _pct(r["metrics"]["overall_lenient"])]
                         if r else ["not run", "not run"])
            lines.append(_row(title, vals))
        lines.append("")
    return lines


def _report_header(dataset: str, p: StudyPreset, wall_s: float, command: str) -> list[str]:
    """The report's opening: the command and machine that made it, the protocol, the preset and what it adds."""
    return [f"# {dataset} study, preset `{p.name}`", "",
            f"Made by `{command}` on {platform.node() or 'this machine'} "
            f"({platform.processor() or platform.machine()}), study wall time of the cells in this run "
            f"{wall_s / 60:.1f} min (cached cells not re-timed; per-cell training times below).", "",
            "All accuracies in percent, OKS with gamma 0.5 (eq. 2.19), distances in 224x224 pixels. "
            "Thesis numbers are copied from the thesis; hsim numbers are measured.", "",
            "Preset: " + ", ".join(f"{k}={v}" for k, v in dataclasses.asdict(p).items()), "",
            "Beyond the paper in this preset: "
            + ("soft-argmax read-out (radius %s px at the model input); " % p.subpixel_radius
               if p.subpixel_radius else "none; ")
            + (f"Gaussian targets sigma {p.target_sigma_px} px; " if p.target_sigma_px else "one-hot targets; ")
            + (f"shift augmentation {p.shift_px} px; " if p.shift_px else "no augmentation; ")
            + ("cosine learning-rate decay." if p.cosine else "constant learning rate."), ""]


def _per_head_table(dataset: str, results: dict, table: str) -> list[str]:
    """Table 6.5 (dual-target) or 6.8 (simplified-sequential): SEA Net's class and per-head accuracy per stage."""
    lines = [f"### Table {table}: SEA Net per head (sigma = 2 px)", "",
             _row("stage", ["classification", "head 1 (2 px)", "head 2 (2 px)", "overall (2 px)",
                            "head 1 (20 px)", "head 2 (20 px)", "overall (20 px)"]), "|" + "---|" * 8]
    for s in range(1, 6):
        th = THESIS[table][s - 1]
        th_vals = [f"{v:g}" for v in th] + ["-"] * (7 - len(th))
        if dataset == "simplified-sequential":
            th_vals = [f"{th[0]:g}", f"{th[1]:g}", f"{th[2]:g}", f"{THESIS['6.6']['sea_net'][s - 1]:g}", "-", "-",
                       f"{THESIS['6.7']['sea_net'][s - 1]:g}"]
        lines.append(_row(f"stage {s} (thesis)", th_vals))
        r = results.get((THESIS_MODEL, s))
        if r:
            mt = r["metrics"]
            lines.append(_row(f"**stage {s} (hsim)**", [_pct(mt["classification"]),
                                                       *[_pct(x) for x in mt["per_head_strict"]],
                                                       _pct(mt["overall_strict"]),
                                                       *[_pct(x) for x in mt["per_head_lenient"]],
                                                       _pct(mt["overall_lenient"])]))
    return lines + [""]


def _stage_tables(dataset: str, p: StudyPreset, results: dict, models: list[str]) -> list[str]:
    """The staged datasets' tables: accuracy per model and stage at 2 px and 20 px, then SEA Net per head."""
    t_strict, t_len, t_heads = ("6.3", "6.4", "6.5") if dataset == "dual-target" else ("6.6", "6.7", "6.8")
    stage_models = [m for m in models if MODEL_SPECS[m].class_head or p.transporter_all_stages]
    return (_stage_table(f"Table {t_strict}: accuracy at sigma = 2 px", results, stage_models,
                         "overall_strict", THESIS[t_strict])
            + _stage_table(f"Table {t_len}: accuracy at sigma = 20 px", results, stage_models,
                           "overall_lenient", THESIS[t_len])
            + _per_head_table(dataset, results, t_heads))


def _table_6_1(dataset: str, results: dict) -> list[str]:
    """Table 6.1's row of ``dataset`` (dual-target: stage 5), beside the thesis's, with SEA Net's heads."""
    s_full = 5 if dataset == "dual-target" else 0
    r = results.get((THESIS_MODEL, s_full))
    th = THESIS["6.1"][dataset]
    lines = [f"### Table 6.1: SEA Net, {dataset}" + (" (stage 5, 900 training images)" if s_full else ""), "",
             _row("", ["classification", "overall, sigma 2 px", "overall, sigma 20 px"]), "|---|---|---|---|",
             _row("thesis", [f"{v:g}" for v in th])]
    if r:
        mt = r["metrics"]
        lines.append(_row("**hsim**", [_pct(mt["classification"]), _pct(mt["overall_strict"]),
                                       _pct(mt["overall_lenient"])]))
        names = {"sequential": ["square", "pentagon", "star", "triangle"]}.get(dataset, ["pentagon", "triangle"])
        lines += ["", "Per head (each channel's argmax against its own keypoint):", "",
                  _row("head", ["sigma 2 px", "sigma 20 px"]), "|---|---|---|"]
        for i, nm in enumerate(names):
            lines.append(_row(nm, [_pct(mt["per_head_strict"][i]), _pct(mt["per_head_lenient"][i])]))
    return lines + [""]


def _paired_test_table(results: dict) -> list[str]:
    """Section 4.2: the heatmap models' paired test (Fig. 4.2) per stage, the Transporter baseline first."""
    lines = ["### Section 4.2: the Transporter pick net's failure, and SEA Net's head removing it", "",
             "Paired test (Fig. 4.2): 100 pairs of images identical but for the cue (square vs circle). "
             "*Same target* = the model picks the same object in both images of a pair (ignores the cue); "
             "*correct object* = the pick is nearest the labelled target's keypoint.", "",
             _row("model (stage)", ["same target", "correct object", "picks pentagon", "2 px (test set)",
                                    "20 px (test set)"]), "|---|---|---|---|---|---|"]
    for m in sorted(HEATMAP_MODELS, key=lambda kind: MODEL_SPECS[kind].class_head):  # the baseline first
        for s in range(1, 6):
            r = results.get((m, s))
            if r and "paired" in r:
                pr = r["paired"]
                lines.append(_row(f"{MODEL_TITLES[m]} ({s})", [_pct(pr["same_target_rate"]),
                                                               _pct(pr["correct_object_rate"]),
                                                               _pct(pr["picks_pentagon_rate"]),
                                                               _pct(r["metrics"]["overall_strict"]),
                                                               _pct(r["metrics"]["overall_lenient"])]))
    return lines + [""]


def _readout_ablation(results: dict) -> list[str]:
    """The cells read out both ways (soft-argmax and integer argmax, the same weights); none: no lines."""
    argmax_rows = [(m, s, r) for (m, s), r in sorted(results.items()) if "metrics_argmax" in r]
    if not argmax_rows:
        return []
    lines = ["### Read-out ablation: the same weights, soft-argmax vs the paper's integer argmax", "",
             _row("model (stage)", ["2 px soft-argmax", "2 px argmax", "20 px soft-argmax", "20 px argmax"]),
             "|---|---|---|---|---|"]
    for m, s, r in argmax_rows:
        lines.append(_row(f"{MODEL_TITLES[m]} ({s})", [_pct(r["metrics"]["overall_strict"]),
                                                       _pct(r["metrics_argmax"]["overall_strict"]),
                                                       _pct(r["metrics"]["overall_lenient"]),
                                                       _pct(r["metrics_argmax"]["overall_lenient"])]))
    return lines + [""]


def _cells_table(results: dict) -> list[str]:
    """One row per cell, in the models' order then by stage: its data, steps, wall times and final loss."""
    lines = ["### Cells", "", _row("model", ["stage", "train images", "steps", "epochs", "train s", "test s",
                                            "final loss"]), "|" + "---|" * 8]
    for (m, s), r in sorted(results.items(), key=lambda kv: (MODELS.index(kv[0][0]), kv[0][1])):
        lines.append(_row(MODEL_TITLES[m], [s, r["train_images"], r["steps"], r["epochs"],
                                            f"{r['train_wall_s']:.0f}", f"{r['test_wall_s']:.1f}",
                                            f"{r['losses'][-1]:.4f}" if r["losses"] else "-"]))
    return lines + [""]


def _box_plots(dataset: str, p: StudyPreset, results: dict, models: list[str], out_dir: Path) -> list[str]:
    """Write each model's box plot of the distances per stage (Figs. 6.12-6.13) as PNG; the report's lines for them."""
    from perception.data.metrics import save_box_plot

    slug = dataset.replace("-", "_")
    plots = []
    for m in models:
        groups = {(f"stage {s}" if s else "all"): np.array(r["metrics"]["distances_px"])
                  for (mm, s), r in sorted(results.items()) if mm == m}
        if groups:
            path = out_dir / f"{slug}_{p.name}_{m}_boxplot.png"
            save_box_plot(path, groups, f"{dataset}: {MODEL_TITLES[m]}, distance to ground truth")
            plots.append(path)
    if not plots:
        return []
    return ["### Box plots (Figs. 6.12-6.13)", ""] + [f"![{pl.stem}]({pl.name})" for pl in plots] + [""]


def _write_report(dataset: str, p: StudyPreset, results: dict, out_dir: Path, wall_s: float,
                  command: str, variants: dict[str, dict] | None = None) -> Path:
    """Write ``out_dir/<dataset>_<preset>.md`` (the thesis's tables beside the cells') and its box plots.

    ``results``: the preset's cells by (model, stage); ``variants``: each variant's SEA Net cells, shown
    as ablations. Returns the markdown's path.
    """
    out_dir.mkdir(parents=True, exist_ok=True)
    lines = _report_header(dataset, p, wall_s, command)
    models = sorted({m for m, _ in results}, key=MODELS.index)
    if dataset in ("dual-target", "simplified-sequential"):
        lines += _stage_tables(dataset, p, results, models)
    if dataset in ("dual-target", "sequential"):
        lines += _table_6_1(dataset, results)
    lines += _variant_lines(dataset, results, variants or {})
    if dataset == "dual-target":
        lines += _paired_test_table(results)
    lines += _readout_ablation(results)
    lines += _cells_table(results)
    lines += _box_plots(dataset, p, results, models, out_dir)
    md = out_dir / f"{dataset.replace('-', '_')}_{p.name}.md"
    md.write_text("\n".join(lines))
    return md


@dataclass(frozen=True)
class CellExecution:
    """How :func:`run_study` runs the cells it finds no cached result for.

    Attributes:
        train: False = run none: only rewrite the report from the cells already cached.
        progress: tqdm bars.
        cell_map: runs the cells: ``cell_map(run_cell, calls, progress=False, device=device)`` yields
            ``run_cell(*call, progress=False, device=device)`` for every call, in any order (e.g. on a
            cluster: ``hsim.loop.ray_tasks.ray_map``); None: one after another here. A cell's figures
            do not depend on where it runs (the preset fixes the torch threads).
        device: where the cells train and test (auto, cpu, cuda).
    """

    train: bool = True
    progress: bool = True
    cell_map: CellMap | None = None
    device: str = "cpu"


def run_study(dataset: str, preset: str, out_dir: Path, models: list[str] | None = None,
              cache_dir: Path = CACHE_DIR, command: str | None = None, variant: str | None = None,
              execution: CellExecution = CellExecution()) -> dict:
    """Run (or resume) a study and write its markdown report and plots.

    Args:
        dataset: "dual-target", "sequential" or "simplified-sequential".
        preset: "cpu" or "thesis".
        out_dir: where the markdown and PNGs go (docs/results in the repository).
        models: subset of MODELS (default: all that the dataset uses).
        cache_dir: per-cell JSON cache.
        command: the command named in the report (default: ``python -m hsim study DATASET --preset P``).
        variant: train the cells of one of VARIANTS instead of the preset's; the
            report (the preset's) shows them as an ablation.
        execution: whether and how the cells not cached are run (:class:`CellExecution`: train,
            progress, cell_map, device); e.g. ``CellExecution(train=False)`` only rewrites the report.

    Returns:
        {"dataset", "preset", "report" (path str), "cells": [cell dicts], "wall_s"}.
    """
    if dataset not in DATASETS:
        raise ValueError(f"unknown dataset {dataset!r}; choose one of {DATASETS}")
    p = globals()["preset"](preset) if isinstance(preset, str) else preset
    p_run = variant_preset(p, variant) if variant else p
    models = list(MODELS if models is None else models)
    for m in models:
        if m not in MODELS:
            raise ValueError(f"unknown model {m!r}; choose from {MODELS}")
    cache = Path(cache_dir) / dataset / p.name
    cache.mkdir(parents=True, exist_ok=True)
    cell_file = lambda m, s, q: cache / f"{m}_stage{s}_{_cell_key(dataset, m, s, q)}.json"  # noqa: E731
    command = command or f"python -m hsim study {dataset} --preset {p.name}"

    def gather(q: StudyPreset, cell_models: list[str]) -> dict[tuple[str, int], dict]:
        return {(m, s): json.loads(cell_file(m, s, q).read_text()) for m, s in _cells(dataset, cell_models, q)
                if cell_file(m, s, q).exists()}

    def report(wall_s: float) -> Path:
        variants = {name: gather(variant_preset(p, name), [THESIS_MODEL]) for name in VARIANTS}
        return _write_report(dataset, p, gather(p, list(MODELS)), Path(out_dir), wall_s, command, variants)

    todo = [(m, s) for m, s in _cells(dataset, models, p_run) if not cell_file(m, s, p_run).exists()]
    t0 = time.perf_counter()
    if todo and execution.train:
        progress, cell_map, device = execution.progress, execution.cell_map, execution.device
        train, test = _datasets(dataset)
        bar = None
        if progress:
            from tqdm import tqdm
            bar = tqdm(total=len(todo), desc=f"{dataset} cells", dynamic_ncols=True)
        calls = [(dataset, m, s, p_run, train, test) for m, s in todo]
        cells = (run_cell(*c, progress=progress, device=device) for c in calls) if cell_map is None else \
            cell_map(run_cell, calls, progress=False, device=device)
        for r in cells:  # (in the order they finish)
            m, s = r["model"], r["stage"]
            f = cell_file(m, s, p_run)
            tmp = f.with_suffix(".tmp")
            tmp.write_text(json.dumps(r))
            tmp.replace(f)
            report(time.perf_counter() - t0)
            if bar is not None:
                bar.update(1)
                bar.set_postfix(last=f"{m}/{s}: {100 * r['metrics']['overall_strict']:.0f}%@2px")
        if bar is not None:
            bar.close()
    md = report(time.perf_counter() - t0)
    results = gather(p_run, models)  # this run's cells (cached or trained)
    return {"dataset": dataset, "preset": p.name, "variant": variant, "report": str(md),
            "wall_s": time.perf_counter() - t0,
            "cells": [{k: v for k, v in r.items() if k not in ("losses",)} |
                      {"metrics": {k: v for k, v in r["metrics"].items() if k != "distances_px"}}
                      for _, r in sorted(results.items(), key=lambda kv: (MODELS.index(kv[0][0]), kv[0][1]))]}
