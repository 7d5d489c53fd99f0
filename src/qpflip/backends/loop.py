"""A minimal closed loop over any :class:`~.base.Backend`: read, policy, command, repeat.

The policy is any function Observation -> (6,) joint velocity (a P controller today, the QP servo
later). The loop never lets an exception escape while motion is commanded: a BackendError ends
the run (reported in the result), anything else (Ctrl-C, a bug in the policy) stops the backend
first and is then re-raised.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from qpflip.backends.base import Backend, Observation
from qpflip.errors import BackendError

log = logging.getLogger(__name__)

Policy = Callable[[Observation], np.ndarray]


@dataclass
class LoopResult:
    """What a run did.

    Attributes:
        cycles: Commands sent.
        wall_time: Host time the loop took [s].
        fault: The BackendError that ended the run early, or None.
        t, q, qd: Observed controller time [s], joint positions and velocities, one row a cycle.
        qd_cmd: Commanded joint velocities, one row a cycle.
    """

    cycles: int = 0
    wall_time: float = 0.0
    fault: BackendError | None = None
    t: list[float] = field(default_factory=list)
    q: list[np.ndarray] = field(default_factory=list)
    qd: list[np.ndarray] = field(default_factory=list)
    qd_cmd: list[np.ndarray] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        """True when the run lasted its whole duration."""
        return self.fault is None

    @property
    def reason(self) -> str:
        """Why the run ended."""
        return "completed" if self.fault is None else str(self.fault)

    def arrays(self) -> dict[str, np.ndarray]:
        """The records as arrays: t (n,), q, qd, qd_cmd (n, 6)."""
        return {
            "t": np.asarray(self.t),
            "q": np.asarray(self.q).reshape(-1, 6),
            "qd": np.asarray(self.qd).reshape(-1, 6),
            "qd_cmd": np.asarray(self.qd_cmd).reshape(-1, 6),
        }


def run_loop(backend: Backend, policy: Policy, duration: float) -> LoopResult:
    """Servo ``backend`` with ``policy`` for ``duration`` seconds of control periods.

    Returns the result (with ``fault`` set when the backend stopped on a fault); the backend is
    stopped at the end in every case, and left open for the caller to close.
    """
    result = LoopResult()
    n = max(1, round(duration / backend.period))
    start = time.monotonic()
    try:
        for _ in range(n):
            obs = backend.read()
            qd = np.asarray(policy(obs), dtype=float)
            backend.command(qd)
            result.cycles += 1
            result.t.append(obs.t)
            result.q.append(obs.q)
            result.qd.append(obs.qd)
            result.qd_cmd.append(qd)
    except BackendError as e:
        result.fault = e
        log.error("run stopped after %d cycles: %s", result.cycles, e)
    except BaseException as e:
        log.error("run interrupted after %d cycles by %s; stopping", result.cycles, type(e).__name__)
        raise
    finally:
        backend.stop()
        result.wall_time = time.monotonic() - start
    return result
