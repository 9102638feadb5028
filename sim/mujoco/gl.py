"""Choose MuJoCo's headless OpenGL backend before mujoco is imported.

MuJoCo reads MUJOCO_GL once, at import. If the user set it, it is respected. Otherwise EGL is
used when it works (Mesa's software EGL needs no GPU or X server),
else OSMesa. Each candidate is probed by creating a tiny context in a child process
(about 0.4 s, once per process). The choice is logged and available as `BACKEND`.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import logging
import os
import subprocess
import sys

log = logging.getLogger("saguri.sim.gl")


_PROBE = ("import mujoco; c = mujoco.GLContext(8, 8); c.make_current(); c.free()")


def _backend_works(name: str) -> bool:
    """Create a tiny context in a child process (a failed GL init can abort the process)."""
    env = dict(os.environ, MUJOCO_GL=name, PYOPENGL_PLATFORM=name)
    try:
        done = subprocess.run([sys.executable, "-c", _PROBE], env=env, timeout=30,
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    except (OSError, subprocess.TimeoutExpired):
        return False
    return done.returncode == 0


def _egl_works() -> bool:
    return ctypes.util.find_library("EGL") is not None and _backend_works("egl")


def _osmesa_present() -> bool:
    return ctypes.util.find_library("OSMesa") is not None and _backend_works("osmesa")


def configure() -> str:
    """Set MUJOCO_GL (unless set) and return the backend name."""
    chosen = os.environ.get("MUJOCO_GL")
    if chosen:
        log.info("MuJoCo rendering backend %s (from MUJOCO_GL)", chosen)
    elif _egl_works():
        chosen = "egl"
        log.info("MuJoCo rendering backend egl")
    elif _osmesa_present():
        chosen = "osmesa"
        log.info("MuJoCo rendering backend osmesa (EGL unavailable)")
    else:
        chosen = "egl"
        log.warning("neither EGL nor OSMesa found; rendering will fail "
                    "(install libegl1 + libgl1-mesa-dri, or libosmesa6)")
    if "mujoco" in sys.modules and os.environ.get("MUJOCO_GL") != chosen:
        log.warning("mujoco was imported before sim.mujoco; MUJOCO_GL=%s may not apply", chosen)
    os.environ["MUJOCO_GL"] = chosen
    if chosen == "osmesa":
        os.environ.setdefault("PYOPENGL_PLATFORM", "osmesa")
    elif chosen == "egl":
        os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
    return chosen


BACKEND = configure()
