"""QP solvers kept alive across control cycles (docs/design.md sec. 4).

Every solver solves ``min 1/2 x'Hx + f'x  s.t.  G x <= h,  lb <= x <= ub`` for a small dense SPD
``H``; ``G`` is (m, n) and may have no rows (``m = 0``: the box QP, the servo's fast path). The
three native ones keep one workspace per problem shape (the box QP and, once it is used, the QP
with ``m`` rows) and *update* it each cycle (no re-setup), warm-started from the previous solution:

- ``daqp``   (default) dual active-set; ``daqp.Model`` with ``update``; the bounds are simple
  bounds, the rows general constraints after them (``A = G``, ``bupper = [ub; h]``,
  ``blower = [lb; -inf]``). Where :mod:`qpflip.servo._daqp` was built and daqp is the release
  it was written for (:data:`DAQP_DIRECT_VERSION`), the same C calls that ``daqp.Model`` makes
  are made from C, without the binding's per-call conversions and copies: the same solutions,
  exit flags and iteration counts (tests/test_daqp_direct.py), ~1 us instead of ~5 us a solve;
- ``osqp``   ADMM; ``osqp.OSQP.update(Px, Ax, q, l, u)`` with ``A = [I; G]`` (dense G pattern);
- ``proxqp`` proximal ALM; ``proxsuite.proxqp.dense.QP`` with native box constraints and ``C = G``.

Any other name that :mod:`qpsolvers` knows is used through ``qpsolvers.solve_qp`` as a generic,
stateless fallback (``qpsolvers:<name>`` forces that path, e.g. ``qpsolvers:daqp``).
:func:`make_solver` raises :class:`UnknownSolverError` listing what is there.
"""

from __future__ import annotations

import functools
import time
from abc import ABC, abstractmethod
from dataclasses import dataclass
from importlib import metadata
from typing import Any, ClassVar

import numpy as np

from qpflip.errors import UnknownSolverError

NATIVE_SOLVERS = ("daqp", "osqp", "proxqp")
_now = time.perf_counter_ns
INF = 1e30
"""Infinite bound for daqp and OSQP (both treat magnitudes >= 1e30 as infinite)."""

try:  # daqp's C functions called directly (servo/_daqp.c); optional: daqp.Model gives the same bits
    from qpflip.servo import _daqp
except ImportError:  # pragma: no cover - exercised where the extension was not built
    _daqp = None  # type: ignore[assignment]

DAQP_DIRECT_VERSION = "0.11.0"
"""The daqp release whose C records :mod:`qpflip.servo._daqp` declares (pyproject.toml pins it)."""


def daqp_direct_library() -> str | None:
    """daqp's extension file if :class:`DaqpSolver` can call its C functions directly: the module
    ``qpflip.servo._daqp`` was built, the installed daqp is :data:`DAQP_DIRECT_VERSION`, and two
    small QPs come out of both paths with the same bits; else None (then ``daqp.Model`` is
    used, with the same results)."""
    return None if _daqp is None else _find_direct_library()


@functools.cache
def _find_direct_library() -> str | None:
    """:func:`daqp_direct_library`'s answer, found once per process (the version look-up alone
    takes ~0.3 ms)."""
    try:
        if metadata.version("daqp") != DAQP_DIRECT_VERSION:
            return None
    except metadata.PackageNotFoundError:  # pragma: no cover - daqp is a dependency
        return None
    import daqp

    library = str(daqp.__file__)
    return library if _direct_agrees(library) else None


def _direct_agrees(library: str) -> bool:
    """Whether the direct path solves two small QPs (a setup, then an update) with the very bits,
    exit flags and iteration counts of ``daqp.Model``: a check that this daqp build has the
    records ``_daqp.c`` declares (a build with other options would not)."""
    import daqp

    H = np.array([[2.0, 0.5, 0.0], [0.5, 1.0, 0.2], [0.0, 0.2, 3.0]])
    f, lb, ub = np.array([1.0, -2.0, 0.5]), np.full(3, -0.3), np.full(3, 0.4)
    x, lam = np.zeros(3), np.zeros(3)
    model = daqp.Model()
    model.setup(H, f, np.zeros((0, 3)), ub, lb, np.zeros(3, dtype=np.int32))
    try:
        ws = _daqp.Workspace(library, H, f, np.zeros((0, 3)), ub, lb, x, lam)
    except (ImportError, ValueError):
        return False
    for k in range(2):
        if k:
            H[0, 0], f[2], ub[1] = 1.5, -1.0, 0.35
            model.update(H, f, None, ub, lb)
        x_ref, _, flag, info = model.solve()
        if ws.solve(H, f, None, ub, lb) != (flag, info["iterations"]) or x.tobytes() != x_ref.tobytes():
            return False
    return True


@dataclass(slots=True)
class SolveResult:
    """One solve: the solution (owned by the solver; copy to keep), success and timing."""

    x: np.ndarray
    ok: bool
    solve_time: float  # [s], the solver call alone
    iterations: int = -1


class QPSolver(ABC):
    """A persistent solver for ``min 1/2 x'Hx + f'x, G x <= h, lb <= x <= ub`` with ``n`` variables.

    ``H`` and ``f`` may be strided views (daqp reads them as they are; the other wrappers copy
    them to contiguous arrays, since some bindings read vectors as raw contiguous memory);
    ``G``, ``h``, ``lb`` and ``ub`` are contiguous. A ``G`` with no rows is the box QP; its
    workspace is separate from the one with rows, so the box QP stays as fast as before.
    """

    name: str = ""

    def __init__(self, n: int) -> None:
        self.n = n
        self._ready = False
        self._rows = -1  # rows of the general workspace (-1: none yet)

    def solve(
        self, H: np.ndarray, f: np.ndarray, G: np.ndarray, h: np.ndarray, lb: np.ndarray, ub: np.ndarray
    ) -> SolveResult:
        """Update the problem data and solve. ``H`` must be symmetric positive definite.

        Args:
            H: (n, n) cost matrix. f: (n,) cost vector.
            G: (m, n) inequality rows (m may be 0). h: (m,) their right-hand sides.
            lb, ub: (n,) bounds.

        Returns:
            The solution (owned by the solver: copy to keep), success, the call's time.
        """
        if G.shape[0] == 0:
            return self.solve_box(H, f, lb, ub)
        return self.solve_rows(H, f, G, h, lb, ub)

    @abstractmethod
    def solve_box(self, H: np.ndarray, f: np.ndarray, lb: np.ndarray, ub: np.ndarray) -> SolveResult:
        """The box QP (``m = 0``): the fast path, one persistent workspace."""

    @abstractmethod
    def solve_rows(
        self, H: np.ndarray, f: np.ndarray, G: np.ndarray, h: np.ndarray, lb: np.ndarray, ub: np.ndarray
    ) -> SolveResult:
        """The QP with rows: a second persistent workspace, set up again only if ``m`` changes."""


BoxQPSolver = QPSolver
"""The former name of :class:`QPSolver` (box-only signature until issue 13)."""


class DaqpSolver(QPSolver):
    """daqp: workspace allocated once, data updated every cycle.

    Args:
        n: Number of variables.
        direct: Call daqp's C functions directly (:mod:`qpflip.servo._daqp`); default: where
            :func:`daqp_direct_library` finds them. ``False`` uses ``daqp.Model``, the same calls
            through daqp's binding (the same results bit for bit, more slowly).

    Raises:
        RuntimeError: ``direct=True`` and the direct path is not available here.
    """

    name = "daqp"

    def __init__(self, n: int, *, direct: bool | None = None) -> None:
        super().__init__(n)
        import daqp

        self._daqp = daqp
        library = daqp_direct_library() if direct is not False else None
        if direct and library is None:
            raise RuntimeError(
                "daqp's C functions cannot be called directly here: qpflip.servo._daqp needs to be "
                f"built (pip install -e .) and daqp to be {DAQP_DIRECT_VERSION}; pass direct=None/False"
            )
        self.direct = library is not None
        self._library = library
        self._model = daqp.Model()
        self._A = np.zeros((0, n))
        self._sense = np.zeros(n, dtype=np.int32)
        self._rows_model = daqp.Model()
        self._bu = self._bl = np.zeros(0)
        self._box_ws: Any = None  # _daqp.Workspace of the box QP (direct), once set up
        self._rows_ws: Any = None  # ... of the QP with rows
        self._x = np.zeros(n)  # the direct path's solutions (SolveResult.x: the solver's memory)
        self._rows_x = np.zeros(n)

    def solve_box(self, H: np.ndarray, f: np.ndarray, lb: np.ndarray, ub: np.ndarray) -> SolveResult:
        t0 = _now()
        ws = self._box_ws
        if ws is not None:  # the servo's every cycle, direct: update the workspace in place, solve
            try:
                exitflag, iterations = ws.solve(H, f, None, ub, lb)
            except TypeError:  # a strided array: daqp.Model copies it to a contiguous one
                H, f, lb, ub = _contiguous(H), _contiguous(f), _contiguous(lb), _contiguous(ub)
                exitflag, iterations = ws.solve(H, f, None, ub, lb)
            return SolveResult(self._x, exitflag >= 1, (_now() - t0) * 1e-9, iterations)
        model = self._model
        if self._ready:  # the servo's every cycle through the binding
            if model.update(H, f, None, ub, lb) < 0:
                return self._failed(t0)
            x, _, exitflag, info = model.solve()
            return SolveResult(x, exitflag >= 1, (_now() - t0) * 1e-9, info["iterations"])
        if self._library is not None:
            H, f, lb, ub = _contiguous(H), _contiguous(f), _contiguous(lb), _contiguous(ub)
            try:
                ws = _daqp.Workspace(self._library, H, f, self._A, ub, lb, self._x, np.zeros(self.n))
            except _daqp.SetupError:
                return self._failed(t0)
            self._box_ws, self._ready = ws, True
            exitflag, iterations = ws.solve(H, f, None, ub, lb)
            return SolveResult(self._x, exitflag >= 1, (_now() - t0) * 1e-9, iterations)
        if model.setup(H, f, self._A, ub, lb, self._sense)[0] < 0:
            return self._failed(t0)
        self._ready = True
        x, _, exitflag, info = model.solve()
        dt = (_now() - t0) * 1e-9
        return SolveResult(x, exitflag >= 1, dt, int(info.get("iterations", -1)))

    def _failed(self, t0: int) -> SolveResult:
        """daqp refused the data (infeasible bounds, or H not positive definite): no solution.
        (daqp.Model ignores a failed update, and its next solve returns the previous solution
        with a success flag; a failed setup leaves it unusable. Neither is passed on here.)"""
        return SolveResult(np.full(self.n, np.nan), False, (_now() - t0) * 1e-9, 0)

    def solve_rows(
        self, H: np.ndarray, f: np.ndarray, G: np.ndarray, h: np.ndarray, lb: np.ndarray, ub: np.ndarray
    ) -> SolveResult:
        t0 = time.perf_counter_ns()
        n, m = self.n, G.shape[0]
        bu, bl = self._bu, self._bl
        if m != self._rows:
            bu, bl = np.empty(n + m), np.full(n + m, -INF)
            self._bu, self._bl = bu, bl
        bu[:n], bu[n:], bl[:n] = ub, h, lb
        if self._library is not None:
            H, f, G = _contiguous(H), _contiguous(f), _contiguous(G)
            if m == self._rows:
                exitflag, iterations = self._rows_ws.solve(H, f, G, bu, bl)
            else:
                self._rows = -1  # (until the setup succeeds)
                try:
                    ws = _daqp.Workspace(self._library, H, f, G, bu, bl, self._rows_x, np.zeros(n + m))
                except _daqp.SetupError:
                    return self._failed(t0)
                self._rows_ws, self._rows = ws, m
                exitflag, iterations = ws.solve(H, f, None, bu, bl)
            dt = (time.perf_counter_ns() - t0) * 1e-9
            return SolveResult(self._rows_x, exitflag >= 1, dt, iterations)
        if m == self._rows:
            if self._rows_model.update(H, f, G, bu, bl) < 0:
                return self._failed(t0)
        else:
            self._rows_model = self._daqp.Model()
            self._rows = -1
            if self._rows_model.setup(H, f, G, bu, bl, np.zeros(n + m, dtype=np.int32))[0] < 0:
                return self._failed(t0)
            self._rows = m
        x, _, exitflag, info = self._rows_model.solve()
        dt = (time.perf_counter_ns() - t0) * 1e-9
        return SolveResult(x, exitflag >= 1, dt, int(info.get("iterations", -1)))


def _contiguous(a: np.ndarray) -> np.ndarray:
    """``a`` as a C-contiguous float64 array (itself if it is one), as daqp.Model converts it."""
    return np.ascontiguousarray(a, dtype=np.float64)


class OsqpSolver(QPSolver):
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
        self._rows_osqp = osqp.OSQP()
        self._ax = self._l = self._u = np.zeros(0)

    _SETTINGS: ClassVar[dict[str, Any]] = dict(
        verbose=False, warm_starting=True, eps_abs=1e-7, eps_rel=1e-7, polishing=False, max_iter=4000
    )

    def solve_box(self, H: np.ndarray, f: np.ndarray, lb: np.ndarray, ub: np.ndarray) -> SolveResult:
        t0 = time.perf_counter_ns()
        f = np.ascontiguousarray(f)
        if self._ready:
            self._osqp.update(Px=H[self._px_index], q=f, l=lb, u=ub)
        else:
            P = self._sparse.csc_matrix((H[self._px_index], self._px_index), shape=H.shape)
            A = self._sparse.identity(self.n, format="csc")
            self._osqp.setup(P=P, q=f, A=A, l=lb, u=ub, **self._SETTINGS)
            self._ready = True
        return self._result(self._osqp, t0)

    def solve_rows(
        self, H: np.ndarray, f: np.ndarray, G: np.ndarray, h: np.ndarray, lb: np.ndarray, ub: np.ndarray
    ) -> SolveResult:
        t0 = time.perf_counter_ns()
        f = np.ascontiguousarray(f)
        n, m = self.n, G.shape[0]
        if m != self._rows:
            # A = [I; G] in CSC with a dense G pattern: column i holds (i, 1) then G[:, i].
            self._ax = np.empty((n, 1 + m))
            self._ax[:, 0] = 1.0
            self._l, self._u = np.full(n + m, -INF), np.empty(n + m)
        ax, lo, up = self._ax, self._l, self._u
        ax[:, 1:] = G.T
        lo[:n], up[:n], up[n:] = lb, ub, h
        if m == self._rows:
            self._rows_osqp.update(Px=H[self._px_index], Ax=ax.ravel(), q=f, l=lo, u=up)
        else:
            P = self._sparse.csc_matrix((H[self._px_index], self._px_index), shape=H.shape)
            indices = np.concatenate([np.concatenate([[i], n + np.arange(m)]) for i in range(n)])
            A = self._sparse.csc_matrix((ax.ravel(), indices, np.arange(n + 1) * (1 + m)), shape=(n + m, n))
            import osqp

            self._rows_osqp = osqp.OSQP()
            # Polished: the Cartesian rows' right-hand sides are braking bounds that a first-order
            # tolerance would erode cycle after cycle; polishing solves the active set exactly.
            settings = {**self._SETTINGS, "polishing": True, "eps_abs": 1e-9, "eps_rel": 1e-9}
            self._rows_osqp.setup(P=P, q=f, A=A, l=lo, u=up, **settings)
            self._rows = m
        return self._result(self._rows_osqp, t0)

    @staticmethod
    def _result(solver: object, t0: int) -> SolveResult:
        res = solver.solve(raise_error=False)  # type: ignore[attr-defined]  # the status is checked below
        dt = (time.perf_counter_ns() - t0) * 1e-9
        ok = res.info.status_val in (1, 2) and res.x is not None and np.all(np.isfinite(res.x))
        return SolveResult(res.x, bool(ok), dt, int(res.info.iter))


class ProxqpSolver(QPSolver):
    """proxsuite.proxqp.dense.QP with native box constraints, updated and warm-started."""

    name = "proxqp"

    def __init__(self, n: int) -> None:
        super().__init__(n)
        from proxsuite import proxqp

        self._proxqp = proxqp
        self._qp = self._make(0)
        self._rows_qp = self._qp
        self._solved = proxqp.QPSolverOutput.PROXQP_SOLVED
        self._l = np.zeros(0)

    def _make(self, m: int) -> object:
        qp = self._proxqp.dense.QP(self.n, 0, m, True)
        qp.settings.eps_abs = 1e-8
        # A warm-started 6-variable solve takes < 30 iterations; without a cap an infeasible QP
        # (Cartesian rows that do not intersect) runs ~10 ms before it is declared so.
        qp.settings.max_iter = 200
        qp.settings.initial_guess = self._proxqp.InitialGuess.WARM_START_WITH_PREVIOUS_RESULT
        qp.settings.verbose = False
        return qp

    def solve_box(self, H: np.ndarray, f: np.ndarray, lb: np.ndarray, ub: np.ndarray) -> SolveResult:
        t0 = time.perf_counter_ns()
        H, f = np.ascontiguousarray(H), np.ascontiguousarray(f)
        qp = self._qp
        if self._ready:
            qp.update(H=H, g=f, l_box=lb, u_box=ub)  # type: ignore[attr-defined]
        else:
            qp.init(H, f, None, None, None, None, None, lb, ub)  # type: ignore[attr-defined]
            self._ready = True
        return self._result(qp, t0)

    def solve_rows(
        self, H: np.ndarray, f: np.ndarray, G: np.ndarray, h: np.ndarray, lb: np.ndarray, ub: np.ndarray
    ) -> SolveResult:
        t0 = time.perf_counter_ns()
        H, f = np.ascontiguousarray(H), np.ascontiguousarray(f)
        m = G.shape[0]
        if m == self._rows:
            self._rows_qp.update(H=H, g=f, C=G, u=h, l_box=lb, u_box=ub)  # type: ignore[attr-defined]
        else:
            self._rows_qp = self._make(m)
            self._l = np.full(m, -np.inf)
            self._rows_qp.init(H, f, None, None, G, self._l, h, lb, ub)  # type: ignore[attr-defined]
            self._rows = m
        return self._result(self._rows_qp, t0)

    def _result(self, qp: object, t0: int) -> SolveResult:
        qp.solve()  # type: ignore[attr-defined]
        dt = (time.perf_counter_ns() - t0) * 1e-9
        res = qp.results  # type: ignore[attr-defined]
        return SolveResult(res.x, res.info.status == self._solved, dt, int(res.info.iter))


class QpsolversSolver(QPSolver):
    """Any solver that :mod:`qpsolvers` knows, called statelessly (generic fallback)."""

    def __init__(self, n: int, name: str) -> None:
        super().__init__(n)
        import qpsolvers

        self.name = name
        self._solve_qp = qpsolvers.solve_qp

    def solve_box(self, H: np.ndarray, f: np.ndarray, lb: np.ndarray, ub: np.ndarray) -> SolveResult:
        return self._call(H, f, None, None, lb, ub)

    def solve_rows(
        self, H: np.ndarray, f: np.ndarray, G: np.ndarray, h: np.ndarray, lb: np.ndarray, ub: np.ndarray
    ) -> SolveResult:
        return self._call(H, f, G, h, lb, ub)

    def _call(
        self,
        H: np.ndarray,
        f: np.ndarray,
        G: np.ndarray | None,
        h: np.ndarray | None,
        lb: np.ndarray,
        ub: np.ndarray,
    ) -> SolveResult:
        t0 = time.perf_counter_ns()
        H, f = np.ascontiguousarray(H), np.ascontiguousarray(f)
        x = self._solve_qp(H, f, G=G, h=h, lb=lb, ub=ub, solver=self.name)
        dt = (time.perf_counter_ns() - t0) * 1e-9
        if x is None or not np.all(np.isfinite(x)):
            return SolveResult(np.full(self.n, np.nan), False, dt)
        return SolveResult(x, True, dt)


def available_solvers() -> list[str]:
    """Names accepted by :func:`make_solver`: the native ones, then every installed qpsolvers backend."""
    try:
        import qpsolvers

        others = sorted(s for s in qpsolvers.available_solvers if s not in NATIVE_SOLVERS)
    except ImportError:  # pragma: no cover - qpsolvers is a dependency
        others = []
    return list(NATIVE_SOLVERS) + others


def make_solver(name: str, n: int, *, compiled: bool | None = None) -> QPSolver:
    """A persistent solver by name (``daqp``, ``osqp``, ``proxqp``, or any qpsolvers backend).

    Args:
        name: The solver's name. n: Number of variables.
        compiled: ``False``: daqp through its Python binding only (``DaqpSolver(direct=False)``);
            otherwise daqp's C functions directly where they can be (the same results).

    Raises:
        UnknownSolverError: naming the solvers installed on this machine.
    """
    if name == "daqp":
        return DaqpSolver(n, direct=False if compiled is False else None)
    if name == "osqp":
        return OsqpSolver(n)
    if name == "proxqp":
        return ProxqpSolver(n)
    available = available_solvers()
    generic = name.removeprefix("qpsolvers:")
    if name in available or (name.startswith("qpsolvers:") and generic in NATIVE_SOLVERS + tuple(available)):
        return QpsolversSolver(n, generic)
    raise UnknownSolverError(f"unknown QP solver {name!r}; available here: {', '.join(available)}")
