"""daqp's C functions called directly (qpflip.servo._daqp) against daqp.Model, its binding.

The oracle is daqp's own Python interface: both paths run daqp's compiled code, so every solution,
exit flag and iteration count must be the same bit for bit, over long sequences of QPs (the
workspace is warm-started: each solve starts from the previous one's working set).
"""

from __future__ import annotations

import os

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from qpflip.servo import solvers
from qpflip.servo.solvers import DaqpSolver, daqp_direct_library

DIRECT = daqp_direct_library() is not None
needs_direct = pytest.mark.skipif(not DIRECT, reason="qpflip.servo._daqp not built, or another daqp release")


def test_direct_path_is_there_in_ci() -> None:
    """.ci/run sets QPFLIP_REQUIRE_KERNEL=1: the direct daqp path must be available there."""
    if os.environ.get("QPFLIP_REQUIRE_KERNEL") != "1":
        pytest.skip("QPFLIP_REQUIRE_KERNEL is not set (only .ci/run requires the compiled modules)")
    assert DIRECT, "qpflip.servo._daqp did not build, or daqp is not the pinned release"


def _random_qp(rng: np.random.Generator, n: int) -> tuple[np.ndarray, ...]:
    J = rng.normal(size=(n, n)) * rng.uniform(0.1, 3.0)
    H = J.T @ J + rng.uniform(1e-3, 1.0) * np.eye(n)
    f = rng.normal(size=n) * rng.uniform(0.1, 10.0)
    lb = -rng.uniform(0.0, 1.0, n)
    ub = rng.uniform(0.0, 1.0, n)
    if rng.random() < 0.1:  # an empty box on one joint: infeasible
        j = rng.integers(n)
        lb[j], ub[j] = 0.5, -0.5
    if rng.random() < 0.1:  # a pinned joint
        j = rng.integers(n)
        lb[j] = ub[j]
    return H, f, lb, ub


def _same(a: solvers.SolveResult, b: solvers.SolveResult) -> bool:
    return a.x.tobytes() == b.x.tobytes() and a.ok == b.ok and a.iterations == b.iterations


@needs_direct
@pytest.mark.parametrize("seed", [0, 1])
def test_box_qp_sequence_matches_the_binding(seed: int) -> None:
    rng = np.random.default_rng(seed)
    n = 6
    direct, binding = DaqpSolver(n, direct=True), DaqpSolver(n, direct=False)
    assert direct.direct and not binding.direct
    H, f, lb, ub = (a.copy() for a in _random_qp(rng, n))  # one set of buffers, as the servo's
    mismatches = failures = 0
    for k in range(3000):
        if k % 4:  # a small change (the warm start decides the path) or a new QP
            new = _random_qp(rng, n)
            if rng.random() < 0.5:
                H += 1e-4 * np.eye(n)
                f += 1e-3 * rng.normal(size=n)
            else:
                for buffer, value in zip((H, f, lb, ub), new):
                    buffer[...] = value
        a = direct.solve_box(H, f, lb, ub)
        b = binding.solve_box(H, f, lb, ub)
        mismatches += not _same(a, b)
        failures += not b.ok
    assert mismatches == 0
    assert 0 < failures < 3000  # the sequence held infeasible boxes too, and solvable ones


@needs_direct
def test_rows_qp_sequence_matches_the_binding() -> None:
    rng = np.random.default_rng(5)
    n = 6
    direct, binding = DaqpSolver(n, direct=True), DaqpSolver(n, direct=False)
    mismatches = 0
    for m in (2, 2, 5, 5, 5, 2, 10):  # a new row count sets the workspace up again
        G = rng.normal(size=(m, n))
        h = rng.uniform(-0.1, 1.0, m)
        for _ in range(200):
            H, f, lb, ub = _random_qp(rng, n)
            G += 1e-2 * rng.normal(size=(m, n))
            a = direct.solve_rows(H, f, G, h, lb, ub)
            mismatches += not _same(a, binding.solve_rows(H, f, G, h, lb, ub))
    assert mismatches == 0


@needs_direct
@settings(max_examples=60, deadline=None)
@given(
    n=st.integers(1, 12),
    m=st.integers(0, 6),
    steps=st.integers(1, 25),
    scale=st.floats(1e-3, 1e3),
    seed=st.integers(0, 2**32 - 1),
)
def test_random_sizes_and_sequences_match_the_binding(
    n: int, m: int, steps: int, scale: float, seed: int
) -> None:
    """Any size, with or without rows, any sequence of updates: the same bits as daqp.Model."""
    rng = np.random.default_rng(seed)
    direct, binding = DaqpSolver(n, direct=True), DaqpSolver(n, direct=False)
    G = rng.normal(size=(m, n))
    h = rng.normal(size=m)
    for _ in range(steps):
        H, f, lb, ub = _random_qp(rng, n)
        H *= scale
        G += 0.1 * rng.normal(size=(m, n))
        if m:
            a, b = direct.solve_rows(H, f, G, h, lb, ub), binding.solve_rows(H, f, G, h, lb, ub)
        else:
            a, b = direct.solve_box(H, f, lb, ub), binding.solve_box(H, f, lb, ub)
        assert _same(a, b)  # (a refused update: NaN on both paths, the same bits)


@needs_direct
def test_strided_arrays_are_read_as_the_binding_reads_them() -> None:
    rng = np.random.default_rng(2)
    n = 6
    direct, binding = DaqpSolver(n, direct=True), DaqpSolver(n, direct=False)
    for _ in range(50):
        H, f, lb, ub = _random_qp(rng, n)
        big = np.zeros((2 * n, 2 * n))
        big[::2, ::2] = H
        fs = np.zeros(2 * n)
        fs[::2] = f
        bounds = np.zeros((2, 2 * n))
        bounds[0, ::2], bounds[1, ::2] = lb, ub
        a = direct.solve_box(big[::2, ::2], fs[::2], bounds[0, ::2], bounds[1, ::2])
        assert _same(a, binding.solve_box(H, f, lb, ub))


@needs_direct
def test_workspace_checks_its_arguments() -> None:
    from qpflip.servo import _daqp

    library = daqp_direct_library()
    n = 3
    H, f, lb, ub = np.eye(n), np.ones(n), -np.ones(n), np.ones(n)
    A, x, lam = np.zeros((0, n)), np.zeros(n), np.zeros(n)
    with pytest.raises(ImportError, match="not loaded"):
        _daqp.Workspace("/nonexistent/daqp.so", H, f, A, ub, lb, x, lam)
    with pytest.raises(ValueError, match="H must hold 9"):
        _daqp.Workspace(library, np.eye(n + 1), f, A, ub, lb, x, lam)
    with pytest.raises(TypeError, match="x must be a C-contiguous, writable"):
        _daqp.Workspace(library, H, f, A, ub, lb, np.zeros(2 * n)[::2], lam)
    with pytest.raises(_daqp.SetupError, match="positive definite"):
        _daqp.Workspace(library, -np.eye(n), f, A, ub, lb, x, lam)
    ws = _daqp.Workspace(library, H, f, A, ub, lb, x, lam)
    with pytest.raises(ValueError, match="f must hold 3"):
        ws.solve(H, np.ones(n + 1), None, ub, lb)
    with pytest.raises(ValueError, match="without rows"):
        ws.solve(H, f, np.zeros((1, n)), ub, lb)
    with pytest.raises(TypeError, match="5 arguments"):
        ws.solve(H, f, None, ub)
    exitflag, iterations = ws.solve(H, f, None, ub, lb)  # still usable after the refused calls
    assert exitflag >= 1 and iterations >= 0
    np.testing.assert_allclose(x, -np.ones(n))  # min 1/2 |x|^2 + 1'x in [-1, 1]^3


@pytest.mark.parametrize("direct", [pytest.param(True, marks=needs_direct), False])
def test_refused_data_is_a_failure_not_the_previous_solution(direct: bool) -> None:
    """daqp.Model ignores a failed update (an empty box), and its next solve returns the previous
    solution as optimal; DaqpSolver reports a failure on both paths, and recovers after it."""
    n = 3
    solver = DaqpSolver(n, direct=direct)
    H, f, lb, ub = np.eye(n), np.ones(n), -np.ones(n), np.ones(n)
    assert solver.solve_box(H, f, lb, ub).ok
    lb[0], ub[0] = 0.5, -0.5
    result = solver.solve_box(H, f, lb, ub)
    assert not result.ok and np.isnan(result.x).all()
    lb[0], ub[0] = -1.0, 1.0
    result = solver.solve_box(H, f, lb, ub)
    assert result.ok and result.x.tolist() == [-1.0, -1.0, -1.0]
    fresh = DaqpSolver(n, direct=direct)  # the same at the setup
    lb[0], ub[0] = 0.5, -0.5
    assert not fresh.solve_box(H, f, lb, ub).ok
    assert not fresh.solve_rows(-H, f, np.ones((1, n)), np.ones(1), -np.ones(n), np.ones(n)).ok
    lb[0], ub[0] = -1.0, 1.0
    assert fresh.solve_box(H, f, lb, ub).ok
    assert fresh.solve_rows(H, f, np.ones((1, n)), np.ones(1), lb, ub).ok


def test_direct_true_without_the_path_says_what_to_do(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(solvers, "daqp_direct_library", lambda: None)
    with pytest.raises(RuntimeError, match="pass direct=None/False"):
        DaqpSolver(6, direct=True)
    assert not DaqpSolver(6).direct  # the default falls back to the binding


def test_the_direct_path_is_refused_where_its_check_cannot_run() -> None:
    """The once-per-process check (two QPs through both paths) fails closed on a library that is
    not daqp's loaded extension."""
    assert solvers._direct_agrees("/nonexistent/daqp.so") is False
    library = daqp_direct_library()
    if library is not None:
        assert solvers._direct_agrees(library) is True
