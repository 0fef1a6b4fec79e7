"""``hsim report``: one self-contained HTML file that parses, with every failed episode and every image."""

from __future__ import annotations

import base64
import json
import shutil
import time
from html.parser import HTMLParser
from pathlib import Path

import cv2
import numpy as np
import pytest

from .conftest import NUT_SCENE, REPO


class _Page(HTMLParser):
    """The page's images (decoded) and element ids."""

    def __init__(self) -> None:
        super().__init__()
        self.images: list[tuple[str, np.ndarray | None]] = []
        self.ids: set[str] = set()
        self.external: list[str] = []

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        a = dict(attrs)
        if a.get("id"):
            self.ids.add(a["id"])
        if tag == "img":
            src = a.get("src") or ""
            if not src.startswith("data:image/png;base64,"):
                self.external.append(src)
                return
            buf = np.frombuffer(base64.b64decode(src.split(",", 1)[1], validate=True), np.uint8)
            self.images.append((a.get("alt") or "", cv2.imdecode(buf, cv2.IMREAD_COLOR)))
        if tag in ("link", "script") and (a.get("href") or a.get("src")):
            self.external.append(a.get("href") or a.get("src"))


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory) -> Path:
    """Three logged oracle episodes of a 4 s nut assembly (each a timeout after a pick), plus the project's
    robustness table copied in."""
    from hsim.loop import RunConfig, run_episodes

    folder = tmp_path_factory.mktemp("report")
    scene = folder / "nut_assembly.xml"
    shutil.copyfile(NUT_SCENE, scene)
    task = json.loads((REPO / "scenes" / "nut_assembly.task.json").read_text())
    task["time_limit_s"] = 4.0
    (folder / "nut_assembly.task.json").write_text(json.dumps(task))
    out = folder / "run"
    run_episodes(RunConfig(scene=scene, perception="oracle", episodes=3, seed=10000, out_dir=out, log_process=False),
                 progress=False)
    shutil.copyfile(REPO / "docs" / "results" / "robustness.json", out / "robustness.json")
    return out


def test_the_report_holds_every_failed_episode_and_every_image_decodes(run_dir, tmp_path) -> None:
    from hsim.cli import main

    summary = json.loads((run_dir / "summary.json").read_text())
    failed = [e["seed"] for e in summary["episodes_list"] if not e["success"]]
    assert failed  # the 4 s limit makes each a timeout
    out = tmp_path / "r.html"
    t0 = time.perf_counter()
    assert main(["report", str(run_dir), "--out", str(out)]) == 0
    assert time.perf_counter() - t0 < 10.0
    page = _Page()
    page.feed(out.read_text(encoding="utf-8"))
    assert not page.external  # self-contained
    assert {f"episode-{s}" for s in failed} <= page.ids
    assert page.images and all(img is not None and img.size for _, img in page.images)
    frames = [img for alt, img in page.images if "last decision" in alt]
    assert len(frames) == len(failed)
    assert any(alt == "latency" for alt, _ in page.images) and any(alt == "robustness" for alt, _ in page.images)
    text = out.read_text(encoding="utf-8")
    assert f"0/{len(summary['episodes_list'])}" in text and "timeout" in text and "python -m hsim inspect" in text
    assert "dim_moved_light" in text  # the robustness table


def test_the_oracles_chosen_pixels_are_the_ground_truth(run_dir) -> None:
    """The truth drawn is the logged /tf poses through the logged calibration: for the oracle it is its own pixels."""
    from hsim.log.reader import read_episode
    from hsim.tools.report import keypoint_offsets_body, keypoints_from_poses
    from hsim.scene import load
    from perception.geometry.camera import project

    scene = load(NUT_SCENE)
    offsets = keypoint_offsets_body(scene.model, scene.task)
    log = read_episode(run_dir / "episode_10000.mcap", decode_images=False)
    cal = log.calibrations[0]
    checked = 0
    for dec in log.decisions:
        m = dec.message
        poses = min((r for r in log.transforms if len(r.poses) > 1), key=lambda r: abs(r.t_s - dec.t_s)).poses
        world = keypoints_from_poses(offsets, poses)
        uv, _ = project(world, cal.K, cal.T_world_cam)
        for name, chosen in m.all_pixels_uv.items():
            if None not in chosen:
                assert np.linalg.norm(uv[scene.task.keypoint_index(name)] - np.array(chosen)) < 0.5, name
                checked += 1
    assert checked >= 4


def test_a_run_without_per_decision_figures_still_reports(run_dir, tmp_path) -> None:
    """An older summary.json (no decision_latency_ms_each) reports each episode's mean instead."""
    from hsim.tools.report import ReportRequest, build_report

    old = tmp_path / "old"
    shutil.copytree(run_dir, old)
    summary = json.loads((old / "summary.json").read_text())
    for e in summary["episodes_list"]:
        e["stats"].pop("decision_latency_ms_each")
        e["mcap"] = str(Path("elsewhere") / Path(e["mcap"]).name)  # a moved folder: found by name
    (old / "summary.json").write_text(json.dumps(summary))
    info = build_report(ReportRequest(old))
    text = Path(info["path"]).read_text()
    assert "mean decision latency" in text and text.count('alt="seed') == len(info["failed_seeds"])
