"""The compiled-model cache: a model read back is the model compiled, and any change to its inputs compiles again."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import mujoco
import numpy as np
import pytest

from hsim.scene import load, load_spec
from hsim.scene import model_cache as mc

from .conftest import REPO


def _bytes(model: mujoco.MjModel) -> np.ndarray:
    buf = np.zeros(mujoco.mj_sizeModel(model), dtype=np.uint8)
    mujoco.mj_saveModel(model, None, buf)
    return buf


@pytest.fixture()
def cache(tmp_path, monkeypatch) -> Path:
    folder = tmp_path / "models"
    monkeypatch.setenv(mc.CACHE_ENV, str(folder))
    return folder


@pytest.mark.parametrize("name", sorted(p.stem for p in (REPO / "scenes").glob("*.xml")
                                        if (p.parent / f"{p.stem}.task.json").exists()))
def test_a_model_read_back_is_the_model_compiled_byte_for_byte(name, cache) -> None:
    path = REPO / "scenes" / f"{name}.xml"
    compiled = load_spec(path).compile()
    first = load(path).model  # compiles and stores
    assert len(list(cache.glob("*.mjb"))) == 1
    second = load(path).model  # reads back
    assert np.array_equal(_bytes(first), _bytes(compiled)) and np.array_equal(_bytes(second), _bytes(compiled))


def test_a_randomised_spec_has_its_own_entry_and_reads_back_whole(cache) -> None:
    from hsim.world.randomize import load_variants, variant

    path = REPO / "scenes" / "nut_assembly.xml"
    randomization = variant(load_variants(REPO / "scenes" / "nut_assembly.variants.json"), "combined")
    plain = load(path)
    prepared = load(path, randomization=randomization)
    again = load(path, randomization=randomization)
    assert len(list(cache.glob("*.mjb"))) == 2 and prepared.model.ngeom > plain.model.ngeom
    assert np.array_equal(_bytes(again.model), _bytes(prepared.model))
    assert again.handles == prepared.handles


def test_the_key_follows_the_mjcf_an_asset_file_and_the_preparation(tmp_path) -> None:
    scene = tmp_path / "nut_assembly.xml"
    shutil.copy(REPO / "scenes" / "nut_assembly.xml", scene)
    spec = load_spec(scene)
    key = mc.spec_key(spec, scene)
    assert mc.spec_key(load_spec(scene), scene) == key  # deterministic
    assert mc.spec_key(spec, scene, b"prepared") != key
    scene.write_text(scene.read_text().replace("<worldbody>", "<worldbody>\n<!-- an edit -->", 1))
    assert mc.spec_key(load_spec(scene), scene) != key
    main = tmp_path / "main.xml"  # an included file is part of the key too
    (tmp_path / "part.xml").write_text("<mujoco><worldbody><geom size='0.1'/></worldbody></mujoco>")
    main.write_text("<mujoco><include file='part.xml'/></mujoco>")
    included = mc.spec_key(load_spec(main), main)
    (tmp_path / "part.xml").write_text("<mujoco><worldbody><geom size='0.2'/></worldbody></mujoco>")
    assert mc.spec_key(load_spec(main), main) != included
    mesh = tmp_path / "box.stl"
    shutil.copy(Path(spec.meshdir) / spec.meshes[0].file, mesh)
    spec.meshes[0].file = str(mesh)
    before = mc.spec_key(spec, scene)
    os.utime(mesh, ns=(1, 1))  # the mesh file changed on disk, its name did not
    assert mc.spec_key(spec, scene) != before


def test_a_damaged_entry_is_compiled_over_and_off_writes_nothing(cache, monkeypatch, tmp_path) -> None:
    monkeypatch.chdir(tmp_path)  # (MuJoCo's warning about the damaged file goes to MUJOCO_LOG.TXT here)
    path = REPO / "scenes" / "stack.xml"
    good = load(path).model
    (entry,) = cache.glob("*.mjb")
    entry.write_bytes(entry.read_bytes()[:1000])  # truncated, as a full disk leaves it
    assert np.array_equal(_bytes(load(path).model), _bytes(good))
    assert entry.stat().st_size == _bytes(good).size  # written whole again
    shutil.rmtree(cache)
    monkeypatch.setenv(mc.CACHE_ENV, "off")
    assert mc.cache_dir() is None and load(path).model.ngeom == good.ngeom and not cache.exists()


def test_a_spec_that_does_not_compile_raises_as_it_would_and_is_never_cached(cache, tmp_path) -> None:
    bad = tmp_path / "bad.xml"
    bad.write_text('<mujoco><worldbody><geom type="sphere" size="-1"/></worldbody></mujoco>')
    with pytest.raises(ValueError):
        mc.compile_cached(load_spec(bad), mc.spec_key(load_spec(bad), bad))
    assert not list(cache.glob("*"))


def test_only_the_most_recently_used_entries_are_kept(tmp_path) -> None:
    for i in range(mc.MAX_ENTRIES + 3):
        p = tmp_path / f"{i:02d}.mjb"
        p.write_bytes(b"x")
        os.utime(p, ns=(i * 10**9, i * 10**9))
    mc._prune(tmp_path)
    assert sorted(p.name for p in tmp_path.glob("*.mjb")) == [f"{i:02d}.mjb" for i in range(3, mc.MAX_ENTRIES + 3)]
