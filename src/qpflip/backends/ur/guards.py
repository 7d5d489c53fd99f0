"""Guards for the UR backend's stop paths: Ctrl-C held during a stop sequence, and blocking
ur_rtde calls bounded in time."""

from __future__ import annotations

import logging
import signal
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

log = logging.getLogger("qpflip.backends.ur.backend")


@contextmanager
def sigint_deferred() -> Iterator[None]:
    """Hold Ctrl-C until the block is done (a stop sequence must not be cut in half)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    pending: list[int] = []
    old = signal.getsignal(signal.SIGINT)
    signal.signal(signal.SIGINT, lambda signum, frame: pending.append(signum))
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old if old is not None else signal.SIG_DFL)
        if pending:
            raise KeyboardInterrupt


def call_bounded(call: Callable[[], Any], what: str, timeout: float) -> Any:
    """Run a blocking ur_rtde call in a worker thread, waiting at most ``timeout`` [s] (ur_rtde
    releases the GIL). Returns its value, or None when it failed or did not return in time (logged;
    never raised: this is for stop paths)."""
    result: dict[str, Any] = {}

    def run() -> None:
        try:
            result["value"] = call()
        except Exception as e:  # reported below, never raised from a stop path
            result["error"] = e

    worker = threading.Thread(target=run, name=f"ur-{what}", daemon=True)
    worker.start()
    worker.join(timeout)
    if worker.is_alive():
        log.error("%s did not return within %g s; abandoned", what, timeout)
        return None
    if "error" in result:
        log.warning("%s failed: %s", what, result["error"])
    return result.get("value")
