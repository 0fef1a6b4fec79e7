"""hsim: a MuJoCo closed-loop hierarchical controller for vision-guided manipulation.

The world and the loop live here: scene loading, task specs and success checks,
rendering, the closed-loop runner, expert demonstrations, MCAP logging, and the
CLI (``python -m hsim ...``). Arm motion lives in :mod:`controllers`, pixels to
decisions in :mod:`perception`.
"""

from __future__ import annotations

import os as _os

# Headless rendering by default: software EGL works on a machine with no GPU
# and no display. A user with a display keeps whatever they set.
if not _os.environ.get("MUJOCO_GL") and not _os.environ.get("DISPLAY"):
    _os.environ["MUJOCO_GL"] = "egl"
# Software GL (Mesa llvmpipe) splits each frame over one thread per core; for
# 128x128 frames the threads cost more than they save (measured: the logged
# closed loop 33 % faster on one thread, pixel-identical). Hardware GL ignores it.
_os.environ.setdefault("LP_NUM_THREADS", "1")

from hsim.errors import HsimError
from hsim.version import __version__

try:  # one Gymnasium id per task scene (hsim/NutAssembly-v0, ...): gymnasium.make works after import hsim
    import gymnasium as _gymnasium  # noqa: F401
except ImportError:  # pragma: no cover - Gymnasium is a dependency; a bare install without it still runs hsim
    pass
else:
    from hsim.envs.registration import register_envs as _register_envs

    _register_envs()

__all__ = ["HsimError", "__version__"]
