"""The study's plumbing (stages, caching, report) on a tiny preset; the CLI parses."""

from __future__ import annotations

import argparse
import dataclasses
import json

import pytest

from perception.studies import study


def _tiny_preset() -> study.StudyPreset:
    return dataclasses.replace(study.preset("cpu"), input_hw=(32, 32), width=0.125, regression_width=0.125,
                               min_steps=2, max_steps=2, heatmap_steps=3, batch_size=4)


def test_presets_and_errors():
    assert study.preset("thesis").input_hw == (224, 224) and study.preset("thesis").epochs == 75
    assert study.preset("thesis").lr == 1e-4 and study.preset("thesis").width == 1.0
    with pytest.raises(ValueError, match="'gpu'"):
        study.preset("gpu")
    with pytest.raises(ValueError, match="'nope'"):
        study.run_study("nope", "cpu", "out")


def test_steps_and_cache_keys_per_model():
    p = study.preset("cpu")
    assert study._train_steps("dual-target", "sea_net", p) == (p.heatmap_steps,) * 2
    assert study._train_steps("dual-target", "yolo", p) == (p.min_steps, p.max_steps)
    assert study._train_steps("sequential", "sea_net", p) == (p.sequential_steps,) * 2
    other = dataclasses.replace(p, target_sigma_px=None, heatmap_steps=p.heatmap_steps + 1)
    # a heatmap-only setting changes the heatmap models' cells and leaves the baselines' cached
    for model, same in [("sea_net", False), ("transporter", False), ("regression", True), ("yolo", True)]:
        assert (study._cell_key("dual-target", model, 5, p) == study._cell_key("dual-target", model, 5, other)) \
            is same
    assert study._cell_key("dual-target", "yolo", 5, p) != study._cell_key("dual-target", "yolo", 4, p)
    assert study._cell_key("dual-target", "yolo", 5, p) != \
        study._cell_key("dual-target", "yolo", 5, dataclasses.replace(p, min_steps=301, max_steps=301))


def test_stage_subsets_by_demonstration():
    from perception.data.synthetic import simplified_sequential
    train = simplified_sequential(10, 0, size=32)
    sub = study._stage_subset(train, 0.3)
    assert len(sub) == 30 and len(set(sub.groups.tolist())) == 3


def test_run_study_tiny_resumes_from_cache(tmp_path, monkeypatch):
    from perception.data import synthetic
    small = {"dual-target": (synthetic.dual_target(10, 0, size=64), synthetic.dual_target(4, 1, size=64))}
    monkeypatch.setattr(study, "_datasets", lambda name: small[name])
    monkeypatch.setattr(study, "_paired_test", lambda model, p: {"pairs": 0, "same_target_rate": 0.0,
                                                                 "correct_object_rate": 1.0,
                                                                 "picks_pentagon_rate": 0.5})
    p = _tiny_preset()
    monkeypatch.setattr(study, "preset", lambda name: p)
    out = tmp_path / "results"
    quiet = study.CellExecution(progress=False)
    r1 = study.run_study("dual-target", "cpu", out, models=["sea_net", "transporter"], execution=quiet,
                         cache_dir=tmp_path / "cache")
    assert len(r1["cells"]) == 6  # SEA Net at 5 stages + the Transporter at stage 5
    md = (out / "dual_target_cpu.md").read_text()
    assert "Table 6.3" in md and "| SEA Net (thesis) | 18 | 53.2 | 92.2 | 100 | 100 |" in md
    assert (out / "dual_target_cpu_sea_net_boxplot.png").exists()
    cached = list((tmp_path / "cache" / "dual-target" / "cpu").glob("*.json"))
    assert len(cached) == 6 and json.loads(cached[0].read_text())["test_images"] == 4
    assert {json.loads(f.read_text())["steps"] for f in cached} == {3}  # heatmap_steps
    monkeypatch.setattr(study, "run_cell", lambda *a, **k: pytest.fail("cached cell re-run"))
    r2 = study.run_study("dual-target", "cpu", out, models=["sea_net", "transporter"], execution=quiet,
                         cache_dir=tmp_path / "cache")
    assert json.dumps(r2["cells"]) == json.dumps(r1["cells"])
    assert "Ablation" not in md


def test_variant_cells_are_cached_apart_and_shown_as_an_ablation(tmp_path, monkeypatch):
    from perception.data import synthetic
    small = (synthetic.simplified_sequential(10, 0, size=64), synthetic.simplified_sequential(2, 1, size=64))
    monkeypatch.setattr(study, "_datasets", lambda name: small)
    p = _tiny_preset()
    monkeypatch.setattr(study, "preset", lambda name: p)
    out, cache = tmp_path / "results", tmp_path / "cache"
    quiet = study.CellExecution(progress=False)
    v = study.run_study("simplified-sequential", "cpu", out, models=["sea_net"], execution=quiet, cache_dir=cache,
                        variant="one-hot")
    assert v["variant"] == "one-hot" and {c["steps"] for c in v["cells"]} == {2}  # min_steps, not heatmap_steps
    md = (out / "simplified_sequential_cpu.md").read_text()
    assert "### Ablation `one-hot`" in md
    assert "| this preset | not run | not run |" in md  # the preset's own cells are not trained by the variant
    main = study.run_study("simplified-sequential", "cpu", out, models=["sea_net"], execution=quiet, cache_dir=cache)
    assert {c["steps"] for c in main["cells"]} == {3}
    assert len(list((cache / "simplified-sequential" / "cpu").glob("*.json"))) == 10
    md = (out / "simplified_sequential_cpu.md").read_text()
    assert "| this preset | not run" not in md and "### Ablation `one-hot`" in md
    with pytest.raises(ValueError, match="'sharp'"):
        study.variant_preset(p, "sharp")


def test_cli_parses_and_reports_errors():
    from hsim.cli import study as cli_study
    from hsim.cli.args import config_from_args
    from hsim.errors import HsimError, StudyError
    parser = argparse.ArgumentParser()
    sub = parser.add_subparsers(dest="cmd")
    cli_study.add_parser(sub)
    args = parser.parse_args(["study", "simplified-sequential", "--preset", "thesis", "--models", "sea_net",
                              "--json"])
    req = config_from_args(cli_study.StudyRequest, args)
    assert req.dataset == "simplified-sequential" and req.preset == "thesis" and req.models == ("sea_net",)
    assert args.json and callable(args.func) and req.variant is None and req.progress
    args = parser.parse_args(["study", "dual-target", "--variant", "one-hot", "--no-progress"])
    assert config_from_args(cli_study.StudyRequest, args).variant == "one-hot"
    assert not config_from_args(cli_study.StudyRequest, args).progress
    with pytest.raises(SystemExit):
        parser.parse_args(["study", "dual-target", "--variant", "sharp"])
    with pytest.raises(SystemExit):
        parser.parse_args(["study", "mnist"])
    assert issubclass(StudyError, HsimError)
