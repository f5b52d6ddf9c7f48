r"""Interrupts that nothing can swallow: SIGINT and SIGTERM end a run the same way.

:class:`Interrupts` installs handlers for both signals. The first signal

- sets a flag that stays set (:attr:`Interrupts.signum`), and
- raises :class:`Interrupted` in the main thread, unless the guard is in a
  :meth:`Interrupts.deferred` block (the cleanup: last zero command, summary, video, plots).

:class:`Interrupted` derives from ``KeyboardInterrupt`` (a ``BaseException``), so the
``except Exception: pass`` of a library (pyrender's ``ShaderProgram.set_uniform`` wraps its GL
calls so) lets it through. An exception raised where Python ignores exceptions (a destructor, a
ctypes callback: "Exception ignored in ...") is lost; the flag is not, and a run loop calls
:meth:`Interrupts.check` once a step, which raises again. A run therefore ends at the latest
one step after the signal, and reports ``stop_rule = "interrupted"`` with exit code 130
(SIGINT) or 143 (SIGTERM).
"""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Iterator

__all__ = ["Interrupted", "Interrupts", "exit_code_of"]

SIGNALS = (signal.SIGINT, signal.SIGTERM)


def exit_code_of(signum: int) -> int:
    """128 + the signal number: 130 for SIGINT, 143 for SIGTERM (the shell's convention)."""
    return 128 + int(signum)


class Interrupted(KeyboardInterrupt):
    """A run interrupted by SIGINT or SIGTERM; ``signum`` says which, ``exit_code`` what to return."""

    def __init__(self, signum: int = signal.SIGINT):
        self.signum = int(signum)
        super().__init__(f"interrupted ({signal.Signals(self.signum).name})")

    @property
    def exit_code(self) -> int:
        return exit_code_of(self.signum)


class Interrupts:
    """Context manager: SIGINT and SIGTERM raise :class:`Interrupted` once and set a lasting flag.

    Outside the main thread (where Python cannot install handlers) it does nothing but keeps
    :meth:`check` and :meth:`deferred` usable. Nested use is allowed: an inner guard shares the
    outer one's state (one run, one flag).
    """

    _active: Interrupts | None = None

    def __init__(self) -> None:
        self.signum: int | None = None
        self.received = 0  # signals seen, for tests: none may be lost
        self._armed = True
        self._old: dict[int, object] = {}
        self._outer: Interrupts | None = None

    # ------------------------------------------------------------------ use
    @property
    def requested(self) -> bool:
        return self.signum is not None

    def check(self) -> None:
        """Raise :class:`Interrupted` if a signal arrived (call once a step)."""
        if self.signum is not None and self._armed:
            raise Interrupted(self.signum)

    @contextlib.contextmanager
    def deferred(self) -> Iterator[None]:
        """Signals only set the flag inside this block (cleanup must run to its end)."""
        armed, self._armed = self._armed, False
        try:
            yield
        finally:
            self._armed = armed

    # ------------------------------------------------------------------ handlers
    def _handler(self, signum, frame) -> None:
        self.received += 1
        if self.signum is None:
            self.signum = int(signum)
            if self._armed:
                raise Interrupted(signum)
        # a second signal while the first is being handled: the flag is set; cleanup goes on

    def __enter__(self) -> Interrupts:
        outer = Interrupts._active
        if outer is not None:  # one run, one flag
            self._outer = outer
            return outer
        if threading.current_thread() is threading.main_thread():
            for s in SIGNALS:
                self._old[s] = signal.getsignal(s)
                signal.signal(s, self._handler)
        Interrupts._active = self
        return self

    def __exit__(self, *exc) -> None:
        if self._outer is not None:
            return
        Interrupts._active = None
        for s, h in self._old.items():
            signal.signal(s, h)  # type: ignore[arg-type]
        self._old.clear()

    @classmethod
    def current(cls) -> Interrupts | None:
        """The active guard, if any (the CLI installs one around every command)."""
        return cls._active
