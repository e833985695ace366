"""Copying objects that hand gains over between threads.

The stack and its controllers take new gains from another thread (the REST handler, the
console) and apply them at the next cycle boundary, under a ``threading.Lock`` held in
``_lock``.  A lock cannot be copied or pickled, yet a copy of a controller mid-run is
what a planner needs (restart the loop from a snapshot, as
:mod:`scenarios.step_transient` does).  :class:`HandoverLock` leaves the lock out of the
copied state and gives the copy a lock of its own: the copy continues exactly as the
original would, and gains handed to one do not reach the other.
"""

from __future__ import annotations

import threading
from typing import Any


class HandoverLock:
    """Mixin for a class whose ``_lock`` guards a gain hand-over (see the module docstring)."""

    _lock: threading.Lock

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state.pop("_lock", None)
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self._lock = threading.Lock()
