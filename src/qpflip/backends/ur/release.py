"""Closing ur_rtde's interfaces without freezing the process for a second.

ur_rtde 1.6.5's ``disconnect()`` (both interfaces) stops the receive thread, closes the sockets and
then sleeps 500 ms; the destructors call ``disconnect()`` again, with its sleep. The Python binding
of ``disconnect()`` releases the GIL; a destructor runs inside Python's deallocation, so it holds
the GIL: dropping a receive and a control interface froze every thread of the process for 1.0 s
(the XELA and camera readers, a status line, a second backend; measured: a 5 ms ticker thread saw
a 1.00 s gap in ``close()``).

:func:`disconnect_and_retire` calls both ``disconnect()`` at once, each on its own thread, so the
two sleeps overlap and the GIL stays free, and then keeps the objects for the life of the process,
so no destructor ever repeats the work: once disconnected, all a destructor would still do is join
an ended thread and sleep. The cost is their memory: none measurable (docs/hardware.md, "Cycle
timing", *Closing*: the resident set stayed at 35.0 MB from 5 to 25 backends).
"""

from __future__ import annotations

import ctypes
import logging
import threading
import time
from typing import Any

log = logging.getLogger("qpflip.backends.ur.backend")

_RETIRED: list[Any] = []
# One reference more than Python knows of: the list (and what it holds) is never deallocated, not
# even when the interpreter clears the modules at exit, where each destructor would sleep again.
ctypes.pythonapi.Py_IncRef(ctypes.py_object(_RETIRED))


def retired_count() -> int:
    """How many ur_rtde interfaces this process has disconnected and keeps (diagnostics)."""
    return len(_RETIRED)


def disconnect_and_retire(interfaces: dict[str, Any], timeout: float) -> bool:
    """Disconnect ur_rtde interfaces concurrently, the GIL released, and keep the objects.

    Args:
        interfaces: Name (for the log) -> ur_rtde interface; nothing else may use them anymore.
        timeout: Bound on the wait for all of them [s]. A ``disconnect()`` still running then
            finishes on its daemon thread.

    Returns:
        True if every ``disconnect()`` returned within ``timeout`` without an error.
    """
    errors: list[str] = []

    def run(name: str, interface: Any) -> None:
        try:
            interface.disconnect()
        except RuntimeError as e:  # a link that died under it: nothing left to close
            errors.append(f"{name}: {e}")

    workers = [
        threading.Thread(target=run, args=item, name=f"ur-disconnect-{item[0]}", daemon=True)
        for item in interfaces.items()
    ]
    _RETIRED.extend(interfaces.values())  # before the threads: whichever reference goes last, none frees
    for w in workers:
        w.start()
    deadline = time.monotonic() + timeout
    for w in workers:
        w.join(max(0.0, deadline - time.monotonic()))
    late = [w.name for w in workers if w.is_alive()]
    if late:
        log.warning("ur_rtde disconnect still running after %.1f s: %s", timeout, ", ".join(late))
    for e in errors:
        log.warning("ur_rtde disconnect failed: %s", e)
    return not late and not errors
