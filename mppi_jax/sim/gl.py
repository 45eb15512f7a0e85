"""An OpenGL backend for offscreen rendering on a machine without a display.

MuJoCo reads ``MUJOCO_GL`` once, at ``import mujoco``: ``mujoco/__init__.py`` imports
``mujoco.rendering.classic.gl_context`` (``mujoco.gl_context`` wraps it), which picks its
``GLContext`` class then (GLFW by default; ``egl`` or ``osmesa`` import ``mujoco.egl`` or
``mujoco.osmesa``, which set ``PYOPENGL_PLATFORM`` before PyOpenGL's first import).
``mujoco.Renderer`` looks the class up in that module each time it makes a context. Any
``import mppi_jax`` imports mujoco, so the command line cannot set the variable before
that; GLFW's default, though, does not import PyOpenGL, so the backend can still be chosen
later, at the first context.

:func:`headless_gl` does that: where neither ``MUJOCO_GL`` nor ``DISPLAY`` is set, it finds
the first of :data:`BACKENDS` that makes a context (in a child process, so that a failed try
leaves this one as it was), sets ``MUJOCO_GL`` to it and has MuJoCo pick its context class
again (``importlib.reload`` of that module: MuJoCo's own choice, as if the variable had been
set before ``import mujoco``). :func:`mppi_jax.sim.render_video` and
:func:`mppi_jax.sim.check_video` call it before their first context; a ``MUJOCO_GL`` set by
the user, or a display, is left alone.
"""

from __future__ import annotations

import functools
import importlib
import os
import subprocess
import sys

__all__ = ["BACKENDS", "headless_gl", "probe"]

#: The headless backends tried, in order: EGL (a GPU's, or Mesa's), then OSMesa (software).
BACKENDS = ("egl", "osmesa")

_PROBE = "import mujoco; mujoco.Renderer(mujoco.MjModel.from_xml_string('<mujoco/>'), 8, 8).close()"


@functools.cache
def probe(backend: str) -> bool:
    """Whether ``MUJOCO_GL=backend`` makes an offscreen context here (a child process, ~1 s).

    Cached per backend for the process.
    """
    env = dict(os.environ, MUJOCO_GL=backend)
    try:
        # close_fds=False lets subprocess use posix_spawn: no fork of a process where JAX
        # may run threads (which JAX warns of).
        r = subprocess.run(
            [sys.executable, "-c", _PROBE],
            env=env,
            stdin=subprocess.DEVNULL,
            capture_output=True,
            close_fds=False,
            timeout=60,
            check=False,
        )
    except (OSError, subprocess.TimeoutExpired):
        return False
    return r.returncode == 0


def headless_gl() -> str | None:
    """Chooses an offscreen OpenGL backend where there is no display and none was chosen.

    Returns:
      The backend now in ``MUJOCO_GL`` (``"egl"`` or ``"osmesa"``) if this call chose it;
      ``None`` if ``MUJOCO_GL`` or ``DISPLAY`` was set (nothing changed) or no backend works
      (nothing changed: the first context then fails with MuJoCo's error).
    """
    if os.environ.get("MUJOCO_GL") or os.environ.get("DISPLAY"):
        return None
    # PyOpenGL takes its platform from PYOPENGL_PLATFORM at its first import, for good.
    platform = os.environ.get("PYOPENGL_PLATFORM", "").lower()
    if platform:
        candidates = [b for b in BACKENDS if b == platform]
    elif "OpenGL" in sys.modules:
        candidates = []  # imported already, for the default platform (GLX)
    else:
        candidates = list(BACKENDS)
    for backend in candidates:
        if probe(backend):
            os.environ["MUJOCO_GL"] = backend
            if "mujoco" in sys.modules:
                importlib.reload(importlib.import_module("mujoco.rendering.classic.gl_context"))
            return backend
    return None
