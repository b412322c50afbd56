"""Bad data stops the run at once: one board of the run's first `BadData`, shared by its proxies.

A proxy that finds bad data itself (an invalid sample it decodes, a second reply to a
query: `zenoh_proxy.ZenohProxy`), or the recorder's proxy that is told of one (the
recorder checks every sample on the run's keys and publishes an ErrorReply on
``keys.fault(run)``), reports it here; every proxy waiting on a reply or data raises it
within its poll interval (0.1 s), and at its next ``check``. Found in a zenoh callback
thread, it is raised in the run's own thread.
"""
from __future__ import annotations

import threading

from castsim.services.orchestrator.errors import BadData

__all__ = ["FaultBoard"]


class FaultBoard:
    """Holds the first `BadData` reported; ``raise_first`` raises it (a no-op before)."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._first: BadData | None = None
        self._listeners: list[threading.Condition] = []

    @property
    def first(self) -> BadData | None:
        return self._first

    def report(self, exc: BadData) -> None:
        """Keep ``exc`` if it is the first, and wake every waiting proxy."""
        with self._lock:
            if self._first is None:
                self._first = exc
            listeners = list(self._listeners)
        for cond in listeners:
            with cond:
                cond.notify_all()

    def raise_first(self) -> None:
        exc = self._first
        if exc is not None:
            raise exc.with_traceback(None)

    def add_listener(self, cond: threading.Condition) -> None:
        """``cond`` is notified on a report."""
        with self._lock:
            self._listeners.append(cond)

    def remove_listener(self, cond: threading.Condition) -> None:
        with self._lock:
            if cond in self._listeners:
                self._listeners.remove(cond)
