"""The off-screen GL context: EGL by default, one pyrender renderer per process.

Import this module before pyrender anywhere in vservo. It

- sets ``PYOPENGL_PLATFORM=egl`` unless the user chose another platform;
- restores ``np.infty`` for pyrender code that still uses it under numpy 2 (mmatl/pyrender#288);
- keeps a single ``OffscreenRenderer`` per process and thread (pyrender's EGL
  ``delete_context`` terminates the shared display and breaks every other renderer), resized
  through its viewport, and warmed up once (the first render compiles the shaders);
- releases that renderer at interpreter exit: with PyOpenGL >= 3.1.10 a context still alive at
  shutdown prints "Unable to import OpenGL.arrays..." and a dict dump on stdout, which broke
  ``snapshot --json`` (measured; shared/RENDERING.md).
"""

from __future__ import annotations

import atexit
import contextlib
import os
import threading

import numpy as np

os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
if not hasattr(np, "infty"):  # pyrender 0.1.45 uses np.infty, removed in numpy 2
    np.infty = np.inf  # type: ignore[attr-defined]

import pyrender  # noqa: E402

__all__ = ["GLUnavailable", "get_renderer", "gl_available", "pyrender"]


class GLUnavailable(RuntimeError):
    """No off-screen GL context could be created (no EGL/Mesa on this machine)."""


_lock = threading.Lock()
_renderer: pyrender.OffscreenRenderer | None = None
_thread: int | None = None
_error: str | None = None


def get_renderer(width: int, height: int) -> pyrender.OffscreenRenderer:
    """The process's renderer, resized to ``width`` x ``height``.

    Raises ``GLUnavailable`` with the reason if no context can be created, and
    ``RuntimeError`` if called from another thread than the one that created it (EGL contexts
    are bound to their thread).
    """
    global _renderer, _thread, _error
    with _lock:
        if _renderer is None:
            if _error is not None:
                raise GLUnavailable(_error)
            try:
                _renderer = pyrender.OffscreenRenderer(width, height)
            except Exception as exc:  # EGL/driver errors come in many types
                _error = (
                    f"cannot create an off-screen GL context with PYOPENGL_PLATFORM="
                    f"{os.environ.get('PYOPENGL_PLATFORM')!r}: {type(exc).__name__}: {exc}. "
                    "Install Mesa's EGL (Debian: libegl1 libgl1 libegl-mesa0 libgl1-mesa-dri)."
                )
                raise GLUnavailable(_error) from exc
            _thread = threading.get_ident()
        if threading.get_ident() != _thread:
            raise RuntimeError("the GL renderer must be used from the thread that created it")
        if _renderer.viewport_width != width or _renderer.viewport_height != height:
            _renderer.viewport_width = width
            _renderer.viewport_height = height
        return _renderer


@atexit.register
def _release() -> None:
    """Delete the process's renderer before the interpreter tears PyOpenGL down."""
    global _renderer
    with _lock:
        if _renderer is not None and threading.get_ident() == _thread:
            with contextlib.suppress(Exception):  # at exit a failing driver must not mask the exit code
                _renderer.delete()
            _renderer = None


def gl_available() -> tuple[bool, str]:
    """(True, "") if an off-screen context works here, else (False, reason)."""
    try:
        get_renderer(8, 8)
        return True, ""
    except GLUnavailable as exc:
        return False, str(exc)
