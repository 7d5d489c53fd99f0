"""QPServo: closed-form agreement, per-row tracking, solver choice, non-finite inputs."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from qpflip.errors import NonFiniteInputError, ShapeError, UnknownSolverError
from qpflip.servo.qp import QPServo
from qpflip.servo.solvers import available_solvers, make_solver
from qpflip.servo.tasks import TaskReferences


@pytest.fixture(scope="module")
def loose_config(ur5_config):
    """Limits so wide that no bound is active: the QP is then unconstrained."""
    lim = replace(ur5_config.limits, velocity_max=np.full(6, 1e3), acceleration_max=np.full(6, 1e6))
    return replace(ur5_config, limits=lim, constraints=())


def closed_form(config, J, q, xi):
    s = config.servo
    W = np.diag(s.task_weights)
    H = J.T @ W @ J + (s.damping + s.posture_weight) * np.eye(6)
    g = J.T @ W @ xi + s.posture_weight * s.posture_gain * (config.q_nominal - q)
    return np.linalg.solve(H, g)


@pytest.mark.parametrize("solver", ["daqp", "proxqp", "osqp", "qpsolvers:daqp"])
def test_unconstrained_solution_is_weighted_damped_least_squares(loose_config, ur5_robot, solver):
    rng = np.random.default_rng(4)
    servo = QPServo(loose_config, robot=ur5_robot, solver=solver)
    tol = 1e-8 if solver != "osqp" else 1e-5  # OSQP is first-order (ADMM): tolerance 1e-7
    for _ in range(10):
        q = loose_config.q_nominal + rng.uniform(-0.4, 0.4, 6)
        refs = TaskReferences(*rng.uniform(-0.02, 0.02, 2), rng.uniform(-0.2, 0.2))
        qd, diag = servo.step(q, np.zeros(6), refs)
        _, J = ur5_robot.kinematics(q)
        expected = closed_form(loose_config, J, q, refs.twist())
        assert diag.status == "ok"
        assert np.max(np.abs(qd - expected)) <= tol * max(1.0, np.max(np.abs(expected)))


@pytest.mark.parametrize(
    "row, refs",
    [(1, TaskReferences(v_t=0.01)), (2, TaskReferences(v_v=0.01)), (3, TaskReferences(omega_x=0.1))],
)
def test_each_task_row_is_tracked_alone(ur5_config, ur5_robot, row, refs):
    servo = QPServo(ur5_config, robot=ur5_robot)
    q, qd = ur5_config.q_nominal.copy(), np.zeros(6)
    for _ in range(60):  # let the acceleration limit ramp the command up
        qd, diag = servo.step(q, qd, refs)
    _, J = ur5_robot.kinematics(q)
    twist = J @ qd
    target = refs.twist()
    assert twist[row] == pytest.approx(target[row], rel=1e-3)
    others = np.delete(twist, row)
    assert np.max(np.abs(others)) < 1e-3 * abs(target[row]) * 10
    assert np.max(np.abs(diag.residual)) < 1e-3 * abs(target[row]) * 10


def test_solvers_agree_on_a_constrained_problem(ur5_config, ur5_robot):
    q = ur5_config.q_nominal.copy()
    qd_prev = np.array([0.02, -0.01, 0.0, 0.03, 0.0, -0.02])
    refs = TaskReferences(0.3, -0.2, 2.0)  # far beyond what one period's acceleration allows
    results = {}
    for name in ("daqp", "osqp", "proxqp", "qpsolvers:daqp"):
        qd, diag = QPServo(ur5_config, robot=ur5_robot, solver=name).step(q, qd_prev, refs)
        assert diag.status == "ok", name
        results[name] = qd
    assert any(b for b in QPServo(ur5_config, robot=ur5_robot).step(q, qd_prev, refs)[1].binding)
    for name, qd in results.items():
        assert np.allclose(qd, results["daqp"], atol=1e-5), name


def test_unknown_solver_lists_the_available_ones(ur5_config):
    with pytest.raises(UnknownSolverError) as err:
        QPServo(ur5_config, solver="no_such_solver")
    for name in available_solvers():
        assert name in str(err.value)
    with pytest.raises(UnknownSolverError):
        make_solver("qpsolvers:no_such_solver", 6)


def test_nonfinite_state_raises_and_nonfinite_reference_decelerates(ur5_config, ur5_robot):
    servo = QPServo(ur5_config, robot=ur5_robot)
    q = ur5_config.q_nominal.copy()
    for bad_q, bad_qd in ((np.full(6, np.nan), np.zeros(6)), (q, np.array([0, 0, np.inf, 0, 0, 0]))):
        with pytest.raises(NonFiniteInputError, match="no command was produced"):
            servo.step(bad_q, bad_qd, TaskReferences())
    qd_prev = np.full(6, 0.5)
    qd, diag = servo.step(q, qd_prev, TaskReferences(np.nan, 0.0, 0.0))
    assert diag.status == "nonfinite_reference"
    assert np.all(np.abs(qd) < np.abs(qd_prev))  # slowing down toward rest
    a_dt = ur5_config.limits.acceleration_max * ur5_config.period
    assert np.all(np.abs(qd - qd_prev) <= a_dt + 1e-12)


def test_wrong_shapes_are_refused(ur5_config, ur5_robot):
    servo = QPServo(ur5_config, robot=ur5_robot)
    with pytest.raises(ShapeError, match=r"q must have shape \(6,\)"):
        servo.step(np.zeros(5), np.zeros(6), TaskReferences())
    with pytest.raises(ShapeError, match="qd_prev"):
        servo.step(ur5_config.q_nominal, np.zeros((6, 1)), TaskReferences())


def test_solver_failure_falls_back_to_the_safest_command(ur5_config, ur5_robot):
    from qpflip.servo.solvers import QPSolver, SolveResult

    servo = QPServo(ur5_config, robot=ur5_robot)

    class Failing(QPSolver):
        name = "failing"

        def solve_box(self, H, f, lb, ub):
            return SolveResult(np.full(6, np.nan), False, 0.0)

        def solve_rows(self, H, f, G, h, lb, ub):
            return SolveResult(np.full(6, np.nan), False, 0.0)

    servo.solver = Failing(6)
    qd_prev = np.array([0.5, -0.5, 0.2, 0.0, 0.01, -0.3])
    qd, diag = servo.step(ur5_config.q_nominal, qd_prev, TaskReferences(0.01))
    assert diag.status == "solver_failed"
    a_dt = ur5_config.limits.acceleration_max * ur5_config.period
    assert np.allclose(qd, np.sign(qd_prev) * np.maximum(np.abs(qd_prev) - a_dt, 0.0))
