"""Compiled models kept on disk: a scene compiles once per machine, not once per process.

A process's first compile of a robosuite scene costs ~1.1 s (MuJoCo reads the Panda's
and the objects' meshes and builds their convex hulls); reading the same model back
from MuJoCo's binary format (MJB) costs ~0.1 s, and the model read back is the one
compiled, byte for byte (a test checks every shipped scene). Every ``hsim run``,
every worker process and every Ray actor starts that much sooner.

The cache is content-addressed (:func:`spec_key`): the MJCF's bytes (and those of every file it includes), MuJoCo's
version, the randomisation the spec was prepared with (and the code that prepared
it), and the path, size and modification time of every mesh, texture, height field
and skin file the spec reads. Change any of them and the scene compiles again. A
file that cannot be read back is compiled over; a write that fails leaves no cache,
never a wrong model. At most :data:`MAX_ENTRIES` models are kept (the least recently
used go first); each is tens of MB (the nut assembly scene's: 65 MB).

``HSIM_MODEL_CACHE`` names the folder (default ``$XDG_CACHE_HOME/hsim/models``, or
``~/.cache/hsim/models``); ``HSIM_MODEL_CACHE=off`` compiles every time.
"""

from __future__ import annotations

import hashlib
import os
import xml.etree.ElementTree as ET
from collections.abc import Iterable
from pathlib import Path

import mujoco

#: The environment variable naming the cache folder, or ``off``.
CACHE_ENV = "HSIM_MODEL_CACHE"
#: Models kept; the least recently used beyond it are removed.
MAX_ENTRIES = 12
_SUFFIX = ".mjb"
_FORMAT = b"hsim-model-cache-1"


def cache_dir() -> Path | None:
    """The cache folder (not created here), or None when ``HSIM_MODEL_CACHE=off`` (or no home folder is known)."""
    value = os.environ.get(CACHE_ENV, "").strip()
    if value.lower() in ("off", "0", "false", "no"):
        return None
    if value:
        return Path(value).expanduser()
    base = os.environ.get("XDG_CACHE_HOME")
    if not base:
        try:
            base = str(Path.home() / ".cache")
        except RuntimeError:  # no HOME and no password entry: no cache, compiled every time
            return None
    return Path(base) / "hsim" / "models"


def _mjcf_files(path: Path, seen: set[Path] | None = None) -> list[Path]:
    """``path`` and every MJCF file it pulls in (``<include file=...>``, ``<model file=...>``), recursively."""
    seen = set() if seen is None else seen
    path = path.resolve()
    if path in seen:
        return []
    seen.add(path)
    out = [path]
    try:
        root = ET.parse(path).getroot()
    except (OSError, ET.ParseError):
        return out  # MuJoCo's parse reports it
    for element in root.iter():
        if element.tag in ("include", "model") and element.get("file"):
            child = Path(element.get("file"))
            out += _mjcf_files(child if child.is_absolute() else path.parent / child, seen)
    return out


def _asset_files(spec: mujoco.MjSpec, mjcf_dir: Path) -> Iterable[str]:
    """Every file the spec's meshes, textures, height fields and skins read, as MuJoCo resolves them."""
    for elements, folder in ((spec.meshes, spec.meshdir), (spec.textures, spec.texturedir),
                             (spec.hfields, spec.meshdir), (spec.skins, spec.meshdir)):
        for element in elements:
            files = [element.file] + list(getattr(element, "cubefiles", []) or [])
            for name in files:
                if name:
                    path = Path(name)
                    if not path.is_absolute():
                        path = Path(folder) / name if folder else mjcf_dir / name
                    yield str(path)


def spec_key(spec: mujoco.MjSpec, mjcf_path: Path, extra: bytes = b"") -> str:
    """The cache key of ``spec``, parsed from ``mjcf_path`` and changed only as ``extra`` says (hex digest).

    ``extra`` must name every change made to the spec after parsing (the randomisation and the code that
    applied it): the key reads the file, not the spec's elements.
    """
    h = hashlib.sha256(_FORMAT)
    files = [f.read_bytes() if f.is_file() else b"missing" for f in _mjcf_files(Path(mjcf_path))]
    for part in (mujoco.__version__.encode(), *files, spec.meshdir.encode(), spec.texturedir.encode(), extra):
        h.update(len(part).to_bytes(8, "little"))
        h.update(part)
    for name in sorted(set(_asset_files(spec, Path(mjcf_path).parent))):
        try:
            st = os.stat(name)
            stamp = f"{name}\0{st.st_size}\0{st.st_mtime_ns}"
        except OSError:
            stamp = f"{name}\0missing"  # MuJoCo's compile reports it; a key all the same
        h.update(stamp.encode() + b"\n")
    return h.hexdigest()


def compile_cached(spec: mujoco.MjSpec, key: str, folder: Path | None = None) -> mujoco.MjModel:
    """``spec.compile()``, or the model compiled earlier under ``key`` (``folder``: default :func:`cache_dir`).

    Raises what ``spec.compile()`` raises (a spec that does not compile is never cached).
    """
    folder = cache_dir() if folder is None else folder
    if folder is None:
        return spec.compile()
    path = folder / f"{key}{_SUFFIX}"
    if path.is_file():
        try:
            model = mujoco.MjModel.from_binary_path(str(path))
        except Exception:  # noqa: BLE001 (truncated, or another MuJoCo's format: compiled over below)
            pass
        else:
            _touch(path)
            return model
    model = spec.compile()
    _store(model, path)
    return model


def _touch(path: Path) -> None:
    try:
        os.utime(path)
    except OSError:
        pass


def _store(model: mujoco.MjModel, path: Path) -> None:
    """Write ``model`` to ``path`` whole or not at all (another process may write the same key meanwhile)."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        mujoco.mj_saveModel(model, str(tmp), None)
        if tmp.stat().st_size != mujoco.mj_sizeModel(model):  # a short write (a full disk) is never an entry
            raise OSError(f"{tmp}: short write")
        os.replace(tmp, path)
    except (OSError, ValueError, mujoco.FatalError):
        tmp.unlink(missing_ok=True)
        return
    _prune(path.parent)


def _prune(folder: Path, keep: int = MAX_ENTRIES) -> None:
    """Remove the least recently used models beyond ``keep``."""
    entries = []
    for p in folder.glob(f"*{_SUFFIX}"):
        try:
            entries.append((p.stat().st_mtime_ns, p))
        except OSError:
            continue
    for _, p in sorted(entries, reverse=True)[keep:]:
        p.unlink(missing_ok=True)


__all__ = ["CACHE_ENV", "MAX_ENTRIES", "cache_dir", "compile_cached", "spec_key"]
