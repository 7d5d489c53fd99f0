"""Box-constrained QP solvers kept alive across control cycles (docs/design.md sec. 4).

Every solver solves ``min 1/2 x'Hx + f'x  s.t.  lb <= x <= ub`` for a small dense SPD ``H``.
The three native ones keep one workspace per servo and are *updated* each cycle (no re-setup),
warm-started from the previous solution:

- ``daqp``   (default) dual active-set; ``daqp.Model`` with ``update`` (bounds as simple bounds);
- ``osqp``   ADMM; ``osqp.OSQP.update(Px, q, l, u)`` with ``A = I``; warm start on;
- ``proxqp`` proximal ALM; ``proxsuite.proxqp.dense.QP`` with native box constraints.

Any other name that :mod:`qpsolvers` knows is used through ``qpsolvers.solve_qp`` as a generic,
stateless fallback (``qpsolvers:<name>`` forces that path, e.g. ``qpsolvers:daqp``).
:func:`make_solver` raises :class:`UnknownSolverError` listing what is there.
"""

from __future__ import annotations

import time
from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np

from qpflip.errors import UnknownSolverError

NATIVE_SOLVERS = ("daqp", "osqp", "proxqp")


@dataclass(slots=True)
class SolveResult:
    """One solve: the solution (owned by the solver; copy to keep), success and timing."""

    x: np.ndarray
    ok: bool
    solve_time: float  # [s], the solver call alone
    iterations: int = -1


class BoxQPSolver(ABC):
    """A persistent solver for ``min 1/2 x'Hx + f'x, lb <= x <= ub`` of fixed size ``n``.

    ``H`` and ``f`` may be strided views (daqp reads them as they are; the other wrappers copy
    them to contiguous arrays, since some bindings read vectors as raw contiguous memory);
    ``lb`` and ``ub`` are contiguous.
    """

    name: str = ""

    def __init__(self, n: int) -> None:
        self.n = n
        self._ready = False

    @abstractmethod
    def solve(self, H: np.ndarray, f: np.ndarray, lb: np.ndarray, ub: np.ndarray) -> SolveResult:
        """Update the problem data and solve. ``H`` must be symmetric positive definite."""


class DaqpSolver(BoxQPSolver):
    """daqp.Model: workspace allocated once, data updated every cycle."""

    name = "daqp"

    def __init__(self, n: int) -> None:
        super().__init__(n)
        import daqp

        self._model = daqp.Model()
        self._A = np.zeros((0, n))
        self._sense = np.zeros(n, dtype=np.int32)

    def solve(self, H: np.ndarray, f: np.ndarray, lb: np.ndarray, ub: np.ndarray) -> SolveResult:
        t0 = time.perf_counter_ns()
        if self._ready:
            self._model.update(H, f, None, ub, lb)
        else:
            self._model.setup(H, f, self._A, ub, lb, self._sense)
            self._ready = True
        x, _, exitflag, info = self._model.solve()
        dt = (time.perf_counter_ns() - t0) * 1e-9
        return SolveResult(x, exitflag >= 1, dt, int(info.get("iterations", -1)))


class OsqpSolver(BoxQPSolver):
    """osqp.OSQP with the identity as constraint matrix; ``Px`` updated in place each cycle."""

    name = "osqp"

    def __init__(self, n: int) -> None:
        super().__init__(n)
        import osqp
        from scipy import sparse

        self._osqp = osqp.OSQP()
        self._sparse = sparse
        self._triu = np.triu_indices(n)
        # CSC of the upper triangle stores column by column: (row, col) ordered by col, then row.
        order = np.lexsort((self._triu[0], self._triu[1]))
        self._px_index = (self._triu[0][order], self._triu[1][order])

    def solve(self, H: np.ndarray, f: np.ndarray, lb: np.ndarray, ub: np.ndarray) -> SolveResult:
        t0 = time.perf_counter_ns()
        f = np.ascontiguousarray(f)
        if self._ready:
            self._osqp.update(Px=H[self._px_index], q=f, l=lb, u=ub)
        else:
            P = self._sparse.csc_matrix((H[self._px_index], self._px_index), shape=H.shape)
            A = self._sparse.identity(self.n, format="csc")
            self._osqp.setup(
                P=P,
                q=f,
                A=A,
                l=lb,
                u=ub,
                verbose=False,
                warm_starting=True,
                eps_abs=1e-7,
                eps_rel=1e-7,
                polishing=False,
                max_iter=4000,
            )
            self._ready = True
        res = self._osqp.solve(raise_error=False)  # the status is checked below
        dt = (time.perf_counter_ns() - t0) * 1e-9
        ok = res.info.status_val in (1, 2) and res.x is not None and np.all(np.isfinite(res.x))
        return SolveResult(res.x, bool(ok), dt, int(res.info.iter))


class ProxqpSolver(BoxQPSolver):
    """proxsuite.proxqp.dense.QP with native box constraints, updated and warm-started."""

    name = "proxqp"

    def __init__(self, n: int) -> None:
        super().__init__(n)
        from proxsuite import proxqp

        self._qp = proxqp.dense.QP(n, 0, 0, True)
        self._qp.settings.eps_abs = 1e-8
        self._qp.settings.initial_guess = proxqp.InitialGuess.WARM_START_WITH_PREVIOUS_RESULT
        self._qp.settings.verbose = False
        self._solved = proxqp.QPSolverOutput.PROXQP_SOLVED

    def solve(self, H: np.ndarray, f: np.ndarray, lb: np.ndarray, ub: np.ndarray) -> SolveResult:
        t0 = time.perf_counter_ns()
        H, f = np.ascontiguousarray(H), np.ascontiguousarray(f)
        if self._ready:
            self._qp.update(H=H, g=f, l_box=lb, u_box=ub)
        else:
            self._qp.init(H, f, None, None, None, None, None, lb, ub)
            self._ready = True
        self._qp.solve()
        dt = (time.perf_counter_ns() - t0) * 1e-9
        res = self._qp.results
        return SolveResult(res.x, res.info.status == self._solved, dt, int(res.info.iter))


class QpsolversSolver(BoxQPSolver):
    """Any solver that :mod:`qpsolvers` knows, called statelessly (generic fallback)."""

    def __init__(self, n: int, name: str) -> None:
        super().__init__(n)
        import qpsolvers

        self.name = name
        self._solve_qp = qpsolvers.solve_qp

    def solve(self, H: np.ndarray, f: np.ndarray, lb: np.ndarray, ub: np.ndarray) -> SolveResult:
        t0 = time.perf_counter_ns()
        x = self._solve_qp(np.ascontiguousarray(H), np.ascontiguousarray(f), lb=lb, ub=ub, solver=self.name)
        dt = (time.perf_counter_ns() - t0) * 1e-9
        ok = x is not None and bool(np.all(np.isfinite(x)))
        return SolveResult(x if ok else np.full(self.n, np.nan), ok, dt)


def available_solvers() -> list[str]:
    """Names accepted by :func:`make_solver`: the native ones, then every installed qpsolvers backend."""
    try:
        import qpsolvers

        others = sorted(s for s in qpsolvers.available_solvers if s not in NATIVE_SOLVERS)
    except ImportError:  # pragma: no cover - qpsolvers is a dependency
        others = []
    return list(NATIVE_SOLVERS) + others


def make_solver(name: str, n: int) -> BoxQPSolver:
    """A persistent solver by name (``daqp``, ``osqp``, ``proxqp``, or any qpsolvers backend).

    Raises:
        UnknownSolverError: naming the solvers installed on this machine.
    """
    if name == "daqp":
        return DaqpSolver(n)
    if name == "osqp":
        return OsqpSolver(n)
    if name == "proxqp":
        return ProxqpSolver(n)
    available = available_solvers()
    generic = name.removeprefix("qpsolvers:")
    if name in available or (name.startswith("qpsolvers:") and generic in NATIVE_SOLVERS + tuple(available)):
        return QpsolversSolver(n, generic)
    raise UnknownSolverError(f"unknown QP solver {name!r}; available here: {', '.join(available)}")
