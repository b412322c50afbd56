"""`stop_grace.first_signal`: a second signal that lands inside the first one's handler
(Python runs handlers in the main thread between bytecodes, so it can land while the
first holds a lock) returns at once instead of waiting for that lock for ever — the
recorder, given pdeathsig's SIGTERM twice (once per thread of the dying launcher it was
handed to), deadlocked so inside `Event.set` and outlived its killed launcher. Real signals to this process; a thread watches for a
deadlock so that a failing test ends."""
from __future__ import annotations

import faulthandler
import signal
import threading

import pytest

from castsim.services.stop_grace import first_signal


@pytest.fixture
def restore_sigusr1():
    old = signal.getsignal(signal.SIGUSR1)
    yield
    signal.signal(signal.SIGUSR1, old)


def _handler_taking(lock: threading.Lock, nested: list[str], calls: list[int]):
    def handler(signum, _frame):
        calls.append(signum)
        if not lock.acquire(timeout=2.0):  # the nested call: the outer one holds it
            nested.append("deadlocked")
            return
        try:
            if len(calls) == 1:
                signal.raise_signal(signal.SIGUSR1)  # runs its handler here, inside the lock
        finally:
            lock.release()
    return handler


def test_without_it_a_nested_signal_waits_for_the_outer_handlers_lock(restore_sigusr1):
    """The failure it prevents, shown with the plain handler (a 2 s timeout in place of for ever)."""
    lock, nested, calls = threading.Lock(), [], []
    signal.signal(signal.SIGUSR1, _handler_taking(lock, nested, calls))
    signal.raise_signal(signal.SIGUSR1)
    assert len(calls) == 2 and nested == ["deadlocked"]


def test_a_second_signal_inside_the_first_handler_returns_at_once(restore_sigusr1):
    lock, nested, calls = threading.Lock(), [], []
    signal.signal(signal.SIGUSR1, first_signal(_handler_taking(lock, nested, calls)))
    signal.raise_signal(signal.SIGUSR1)
    assert calls == [signal.SIGUSR1] and nested == []
    signal.raise_signal(signal.SIGUSR1)  # and any later one: the stop is already under way
    assert calls == [signal.SIGUSR1]


def test_the_recorders_handler_does_not_wait_on_a_lock_the_interrupted_stop_holds(tmp_path):
    """The recorder's real handler (`recorder.service.stop_handler`): its second call, made
    while its stop Event's lock is held (as by a first call interrupted inside
    `Event.set`), returns; its first armed the watchdog before stopping."""
    from castsim.protocol.session import ZenohSettings
    from castsim.recorder.service import RecorderService, stop_handler

    service = RecorderService("t", tmp_path / "x.mcap", ZenohSettings())
    on_signal = stop_handler(service)
    try:
        on_signal(signal.SIGTERM, None)
        assert service._stop.is_set()
        held = service._stop._cond  # what a first call inside Event.set holds
        with held:
            t = threading.Thread(target=on_signal, args=(signal.SIGHUP, None), daemon=True)
            t.start()
            t.join(5.0)
            alive = t.is_alive()
        assert not alive, "the second signal waited for the stop's lock"
    finally:
        faulthandler.cancel_dump_traceback_later()  # the first call armed the recorder's watchdog
