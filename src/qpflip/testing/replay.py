"""A run's observations recorded, and replayed to a controller without the world behind them.

:class:`RecordingBackend` wraps any :class:`~qpflip.backends.base.Backend` and keeps every
observation it returns and every command it takes. :class:`ReplayBackend` hands those
observations back in turn and only keeps the commands: a world that costs nothing.

Two uses:

- the controller is a function of what it reads: replayed the observations of a run, it sends
  the same commands, bit for bit, and logs the same rows (tests/test_replay.py). It reads nothing
  else from the simulator (docs/design.md, the backend protocol);
- timing the controller alone: ``benchmarks/episode_split.py`` runs an episode and its replay
  and splits the wall time between the controller and the simulated world (docs/benchmarks.md).

A replay can only follow the recorded run: a controller that reads more than was recorded
(another configuration, a changed controller) gets :class:`ReplayDivergedError`.
"""

from __future__ import annotations

import numpy as np

from qpflip.backends.base import Backend, Observation
from qpflip.errors import QpflipError


class ReplayDivergedError(QpflipError):
    """The controller read more observations than the recorded run holds: it did not follow
    the run (another configuration or controller than the one recorded)."""


class RecordingBackend:
    """``backend`` with every observation it returns and every command it takes kept.

    Attributes:
        observations: What :meth:`read` returned, in order (the objects themselves).
        commands: Copies of the commands, in order.
    """

    def __init__(self, backend: Backend) -> None:
        self._backend = backend
        self.observations: list[Observation] = []
        self.commands: list[np.ndarray] = []

    @property
    def period(self) -> float:
        """The wrapped backend's control period [s]."""
        return self._backend.period

    def read(self) -> Observation:
        """The wrapped backend's observation, kept."""
        obs = self._backend.read()
        self.observations.append(obs)
        return obs

    def command(self, qd: np.ndarray) -> None:
        """Keep a copy of ``qd`` and pass it on."""
        self.commands.append(np.array(qd, dtype=float))
        self._backend.command(qd)

    def stop(self) -> None:
        """Stop the wrapped backend."""
        self._backend.stop()

    def close(self) -> None:
        """Close the wrapped backend."""
        self._backend.close()

    def __enter__(self) -> RecordingBackend:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class ReplayBackend:
    """The observations of a recorded run, handed back in turn; commands are only kept.

    Args:
        period: The recorded backend's control period [s].
        observations: The recorded observations (:attr:`RecordingBackend.observations`).

    Attributes:
        commands: Copies of the commands received, in order.
    """

    def __init__(self, period: float, observations: list[Observation]) -> None:
        self._period = period
        self._observations = observations
        self._next = 0
        self.commands: list[np.ndarray] = []

    @property
    def period(self) -> float:
        """The recorded control period [s]."""
        return self._period

    def read(self) -> Observation:
        """The next recorded observation.

        Raises:
            ReplayDivergedError: every recorded observation has been read already.
        """
        if self._next >= len(self._observations):
            raise ReplayDivergedError(
                f"the controller read more than the {len(self._observations)} recorded observations: "
                "it did not follow the recorded run (replay it with the recorded configuration)"
            )
        obs = self._observations[self._next]
        self._next += 1
        return obs

    def command(self, qd: np.ndarray) -> None:
        """Keep a copy of ``qd`` (the world does not move)."""
        self.commands.append(np.array(qd, dtype=float))

    def stop(self) -> None:
        """Nothing moves: nothing to stop."""

    def close(self) -> None:
        """Nothing to release."""

    def __enter__(self) -> ReplayBackend:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
