"""servo.app._signals: SIGINT and SIGTERM interrupts that an ``except Exception`` cannot swallow."""

from __future__ import annotations

import os
import signal
import time

import pytest

from vservo.servo.app._signals import Interrupted, Interrupts, exit_code_of


def _swallowing_call():
    """pyrender's ShaderProgram.set_uniform pattern: every Exception is dropped."""
    try:  # noqa: SIM105 - the pattern under test, written as pyrender writes it
        time.sleep(0.5)
    except Exception:  # noqa: BLE001
        pass


@pytest.mark.parametrize("sig, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_an_interrupt_passes_except_exception(sig, code):
    with Interrupts() as guard, pytest.raises(Interrupted) as e:
        os.kill(os.getpid(), sig)
        _swallowing_call()
    assert e.value.signum == sig and e.value.exit_code == code == exit_code_of(sig)
    assert guard.signum == sig and guard.received == 1
    assert isinstance(e.value, KeyboardInterrupt) and not isinstance(e.value, Exception)


def test_the_flag_survives_a_lost_exception_and_check_raises_again():
    with Interrupts() as guard:
        try:
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(0.2)
        except Interrupted:
            pass  # lost, as in a destructor or a ctypes callback
        assert guard.requested
        with pytest.raises(Interrupted) as e:
            guard.check()
        assert e.value.signum == signal.SIGTERM


def test_deferred_cleanup_is_not_cut_and_a_second_signal_is_counted():
    done = []
    with Interrupts() as guard:
        with pytest.raises(Interrupted):
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(0.2)
        with guard.deferred():
            os.kill(os.getpid(), signal.SIGINT)  # a second Ctrl-C during the cleanup
            time.sleep(0.05)
            done.append("summary written")
        assert done == ["summary written"] and guard.received == 2 and guard.signum == signal.SIGINT


def test_handlers_are_restored_and_nested_guards_share_one_flag():
    before = signal.getsignal(signal.SIGTERM), signal.getsignal(signal.SIGINT)
    with Interrupts() as outer:
        with Interrupts() as inner:
            assert inner is outer
        assert signal.getsignal(signal.SIGTERM) == outer._handler  # the inner exit restored nothing
    assert (signal.getsignal(signal.SIGTERM), signal.getsignal(signal.SIGINT)) == before
    assert Interrupts.current() is None
