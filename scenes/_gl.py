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

__all__ = ["GLUnavailable", "get_renderer", "gl_available", "pyrender", "render_color"]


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


def _read_color_only(inner, scene, flags):
    """pyrender's ``Renderer._read_main_framebuffer`` without the depth buffer.

    pyrender always blits, reads back and linearizes the depth (a float image as large as
    the colour one) even when only colour is wanted; this reads the resolved colour only.
    Returns ``(color (H, W, 3|4) uint8, None)``.
    """
    from OpenGL import GL

    width, height = inner._main_fb_dims[0], inner._main_fb_dims[1]
    GL.glBindFramebuffer(GL.GL_READ_FRAMEBUFFER, inner._main_fb_ms)
    GL.glBindFramebuffer(GL.GL_DRAW_FRAMEBUFFER, inner._main_fb)
    GL.glBlitFramebuffer(0, 0, width, height, 0, 0, width, height, GL.GL_COLOR_BUFFER_BIT, GL.GL_LINEAR)
    GL.glBindFramebuffer(GL.GL_READ_FRAMEBUFFER, inner._main_fb)
    rgba = bool(flags & pyrender.RenderFlags.RGBA)
    buf = GL.glReadPixels(0, 0, width, height, GL.GL_RGBA if rgba else GL.GL_RGB, GL.GL_UNSIGNED_BYTE)
    color = np.frombuffer(buf, dtype=np.uint8).reshape((height, width, 4 if rgba else 3))
    return np.flip(color, axis=0), None


def render_color(renderer: pyrender.OffscreenRenderer, scene, flags) -> np.ndarray:
    """Render ``scene`` and read back the colour image only (no depth readback).

    Falls back to pyrender's full read (colour and depth) where the private renderer state
    this relies on is missing (another pyrender version).
    """
    inner = getattr(renderer, "_renderer", None)
    if inner is None or not all(hasattr(inner, a) for a in ("_main_fb", "_main_fb_ms", "_read_main_framebuffer")):
        out = renderer.render(scene, flags=flags)
        return out[0] if isinstance(out, tuple) else out
    inner._read_main_framebuffer = lambda sc, fl: _read_color_only(inner, sc, fl)
    try:
        color, _ = renderer.render(scene, flags=flags)
    finally:
        del inner._read_main_framebuffer  # back to the class's method
    return color
