"""Foxglove: the layout references only topics a real episode logs; /hsim/scene decodes with Foxglove's own
schema, in the frames of /tf, and shows what the decisions targeted."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from .conftest import NUT_SCENE, REPO


@pytest.fixture(scope="module")
def episode(tmp_path_factory) -> Path:
    """A real logged oracle episode (4 s of the nut assembly: a decision, a pick, a second decision, a timeout),
    through the log writer process as `hsim run` logs."""
    from hsim.loop import RunConfig, run_episodes

    folder = tmp_path_factory.mktemp("scene4s")
    scene = folder / "nut_assembly.xml"
    shutil.copyfile(NUT_SCENE, scene)
    task = json.loads((REPO / "scenes" / "nut_assembly.task.json").read_text())
    task["time_limit_s"] = 4.0
    (folder / "nut_assembly.task.json").write_text(json.dumps(task))
    summary = run_episodes(RunConfig(scene=scene, perception="oracle", episodes=1, seed=10000,
                                     out_dir=folder / "run", log_process=True), progress=False)
    return Path(summary["episodes_list"][0]["mcap"])


def test_every_topic_the_layout_references_is_in_a_real_log(episode) -> None:
    from hsim.tools.foxglove_layout import layout_for_log, layout_topics
    from hsim.log.reader import read_episode

    layout = layout_for_log(episode)
    referenced = layout_topics(layout)
    logged = set(read_episode(episode, decode_images=False).topics)
    assert referenced <= logged, sorted(referenced - logged)
    assert {"/hsim/scene", "/hsim/decision", "/joint_states"} <= referenced
    assert any(t.endswith("/overlay") for t in referenced) and any(t.endswith("/keypoints") for t in referenced)
    panels = {m for m in __import__("re").findall(r'"panelType":"(\w+)"', layout.to_json())}
    assert {"Image", "ThreeDee", "StateTransitions", "Plot"} <= panels


def test_layout_topics_sees_a_topic_the_log_lacks() -> None:
    """The check can fail: a layout naming another camera references topics no log of this task has."""
    from hsim.tools.foxglove_layout import episode_layout, layout_topics

    topics = layout_topics(episode_layout("no_such_camera", ["j1"]))
    assert "/camera/no_such_camera/image" in topics and "/joint_states" in topics


def test_every_scene_update_decodes_with_foxglove_schema_in_the_frames_of_tf(episode) -> None:
    import foxglove.messages
    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory

    from hsim.log.reader import read_episode
    from hsim.world.task import load_task, task_path_for

    log = read_episode(episode, decode_images=False)
    frames = {"world"} | {name for rec in log.transforms for name in rec.poses}
    factory = DecoderFactory()
    entities: dict[str, list] = {}
    with open(episode, "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages(topics=["/hsim/scene"]):
            assert schema.name == "foxglove.SceneUpdate" and channel.message_encoding == "protobuf"
            assert schema.data == foxglove.messages.SceneUpdate.get_schema().data  # Foxglove's schema, exactly
            update = factory.decoder_for("protobuf", schema)(message.data)
            for e in update.entities:
                assert e.frame_id in frames, e.frame_id
                entities.setdefault(e.id, []).append((message.log_time * 1e-9, e))
    task = load_task(task_path_for(Path(log.outcome.scene)))
    assert {f"static/{task.table_body}", *(f"static/{b}" for b in task.success.target_bodies)} <= set(entities)
    assert "targets" in entities and "grasp" in entities and any(k.startswith("path/") for k in entities)
    for body in task.success.target_bodies:  # a peg drawn in its own /tf frame, following it
        (_, e), = entities[f"static/{body}"]
        assert e.frame_id == body and e.frame_locked and (len(e.cubes) + len(e.cylinders)) == 1
    # each decision's targets are the spheres drawn at its time
    for rec in log.decisions:
        drawn = [e for t, e in entities["targets"] if abs(t - rec.t_s) < 1e-9]
        assert len(drawn) == 1
        want = np.array([p for p in rec.message.target_world_m.values()], dtype=float).reshape(-1, 3)
        got = np.array([[s.pose.position.x, s.pose.position.y, s.pose.position.z] for s in drawn[0].spheres]).reshape(-1, 3)
        np.testing.assert_allclose(got, want, atol=1e-9)
    # a pick's path runs from where the grip site was to its waypoints, the lowest of which is the grasp pose
    (t_path, path), = [(t, e) for k, v in entities.items() if k.startswith("path/") for t, e in v][:1]
    pts = np.array([[p.x, p.y, p.z] for p in path.lines[0].points])
    grasp = entities["grasp"][0][1].arrows[0].pose.position
    assert len(pts) >= 3 and np.isclose(pts[1:, 2].min(), grasp.z)
    ee = min((r for r in log.transforms if "ee" in r.poses), key=lambda r: abs(r.t_s - t_path)).poses["ee"].pos_m
    assert np.linalg.norm(pts[0] - ee) < 0.01


def test_inspect_writes_the_layout(episode, tmp_path, capsys) -> None:
    from hsim.cli import main

    out = tmp_path / "layout.json"
    assert main(["inspect", str(episode.parent), "--foxglove-layout", str(out)]) == 0
    layout = json.loads(out.read_text())
    assert layout["version"] == 1 and layout["content"]["type"] == "split"
    assert "foxglove layout:" in capsys.readouterr().out
