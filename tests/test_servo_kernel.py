"""The servo's compiled kernel (servo/_kernel.c) against its pure-Python path, bit for bit."""

from __future__ import annotations

import os

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from qpflip.errors import NonFiniteInputError
from qpflip.servo import qp
from qpflip.servo.qp import KERNEL_AVAILABLE, QPServo
from qpflip.servo.tasks import TaskReferences

needs_kernel = pytest.mark.skipif(not KERNEL_AVAILABLE, reason="qpflip.servo._kernel was not built")


def test_the_kernel_is_built_where_ci_requires_it():
    """.ci/run sets QPFLIP_REQUIRE_KERNEL=1: an install whose C build failed (it is optional, and
    pip goes on without it) must not pass CI on the slow path unnoticed."""
    if os.environ.get("QPFLIP_REQUIRE_KERNEL") != "1":
        pytest.skip("QPFLIP_REQUIRE_KERNEL is not set (only .ci/run requires the compiled kernel)")
    assert KERNEL_AVAILABLE, "qpflip.servo._kernel did not build: see pip's build output"


def _bits(x: np.ndarray) -> bytes:
    """The exact bytes (signed zeros and NaN payloads included)."""
    return np.ascontiguousarray(x, dtype=np.float64).tobytes()


def _same_step(a: QPServo, b: QPServo, q, qd_prev, refs) -> np.ndarray:
    qa, da = a.step(q, qd_prev, refs)
    qb, db = b.step(q, qd_prev, refs)
    assert _bits(qa) == _bits(qb)
    assert da.status == db.status
    assert _bits(da._bounds) == _bits(db._bounds)
    assert _bits(a._H) == _bits(b._H) and _bits(a._f) == _bits(b._f)
    assert da.binding == db.binding
    assert da.constraint_conflicts == db.constraint_conflicts
    assert _bits(da.conflict) == _bits(db.conflict)
    if a.constraints is not None:
        assert b.constraints is not None
        assert _bits(a.constraints.G) == _bits(b.constraints.G)
        assert _bits(a.constraints.h) == _bits(b.constraints.h)
        assert a.constraints.evaluations == b.constraints.evaluations
    return qa


@pytest.fixture(scope="module")
def pair(ur5_config):
    """The robot file's servo (its Cartesian half-spaces included), compiled and not."""
    return QPServo(ur5_config, compiled=True), QPServo(ur5_config, compiled=False)


@pytest.fixture(scope="module")
def box_pair(ur5_config):
    """The joint limits alone (the box QP every cycle)."""
    config = ur5_config.with_constraints(())
    return QPServo(config, compiled=True), QPServo(config, compiled=False)


def _references():
    finite = st.floats(-2.0, 2.0).map(lambda e: 10.0**e) | st.just(0.0) | st.just(-0.0)
    signed = st.tuples(finite, st.sampled_from([-1.0, 1.0])).map(lambda t: t[0] * t[1] * 0.01)
    comp = signed | st.sampled_from([np.nan, np.inf, -np.inf])
    return st.tuples(comp, comp, comp).map(lambda c: TaskReferences(*c))


@needs_kernel
@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    u=st.lists(st.floats(-0.05, 1.05), min_size=6, max_size=6),
    v=st.lists(st.floats(-1.2, 1.2) | st.just(-0.0), min_size=6, max_size=6),
    refs=st.lists(_references(), min_size=1, max_size=4),
    constraints=st.booleans(),
)
def test_compiled_and_python_paths_give_the_same_bits(pair, box_pair, ur5_config, u, v, refs, constraints):
    """Inside, at and beyond the joint limits, moving up to past the caps, any references (NaN and
    inf among them): the same command, status, box, cost, rows and diagnostics, for 8 cycles."""
    a, b = pair if constraints else box_pair
    lim = ur5_config.limits
    q = lim.q_min + np.array(u) * (lim.q_max - lim.q_min)
    qd = np.array(v) * lim.velocity_max
    for k in range(8):
        qd_new = _same_step(a, b, q, qd, refs[k % len(refs)])
        q, qd = q + qd_new * ur5_config.period, qd_new


@needs_kernel
def test_a_closed_loop_near_the_table_gives_the_same_bits(pair, ur5_config):
    """1500 cycles of a press toward the table planes (rows evaluated and active), both paths."""
    a, b = pair
    q, qd = ur5_config.q_nominal.copy(), np.zeros(6)
    rng = np.random.default_rng(3)
    for k in range(1500):
        refs = TaskReferences(0.01 * np.sin(k / 50), -0.02 + 0.01 * rng.normal(), 0.1 * rng.normal())
        qd_new = _same_step(a, b, q, qd, refs)
        q, qd = q + qd_new * ur5_config.period, qd_new
    assert a.constraints is not None and a.constraints.evaluations > 0


@needs_kernel
@pytest.mark.parametrize("solver", ["daqp", "osqp", "proxqp"])
def test_every_native_solver_gives_the_same_bits_on_both_paths(ur5_config, solver):
    """300 closed-loop cycles per solver. ProxQP's results.x is a view of its own memory (and
    its next warm start): the compiled projection must write a new array, never into x."""
    a = QPServo(ur5_config, solver=solver, compiled=True)
    b = QPServo(ur5_config, solver=solver, compiled=False)
    q, qd = ur5_config.q_nominal.copy(), np.zeros(6)
    kept = []
    for k in range(300):
        refs = TaskReferences(0.02 * np.sin(k / 40), -0.01 * np.cos(k / 30), 0.2 * np.sin(k / 25))
        qd_new = _same_step(a, b, q, qd, refs)
        kept.append((qd_new, qd_new.copy()))
        q, qd = q + qd_new * ur5_config.period, qd_new
    assert all(_bits(x) == _bits(copy) for x, copy in kept)  # no command changed after it was returned


@needs_kernel
@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_joint_inputs_raise_the_same_error(pair, ur5_config, bad):
    a, b = pair
    q = ur5_config.q_nominal.copy()
    q[2] = bad
    refs = TaskReferences(0.0, 0.0, 0.0)
    messages = []
    for servo in (a, b):
        with pytest.raises(NonFiniteInputError) as err:
            servo.step(q, np.zeros(6), refs)
        messages.append(str(err.value))
        with pytest.raises(NonFiniteInputError):
            servo.step(ur5_config.q_nominal, q - ur5_config.q_nominal, refs)
    assert messages[0] == messages[1]


@needs_kernel
def test_huge_joint_inputs_raise_the_same_error(pair, ur5_config):
    """A state whose square overflows (1e200) is refused by both paths, with the same message."""
    a, b = pair
    qd = np.zeros(6)
    qd[0] = 1e200
    messages = []
    for servo in (a, b):
        with pytest.raises(NonFiniteInputError, match="huge") as err, pytest.warns(RuntimeWarning):
            servo.step(ur5_config.q_nominal.copy(), qd, TaskReferences(0.0, 0.0, 0.0))
        messages.append(str(err.value))
    assert messages[0] == messages[1]


@needs_kernel
def test_the_kernel_checks_its_arguments():
    from qpflip.servo import _kernel

    x = np.zeros(6)
    with pytest.raises(ValueError, match=r"\(6,\) float64"):
        _kernel.clip(x, np.zeros(5), np.ones(6), np.empty(6))
    with pytest.raises(ValueError, match=r"\(6,\) float64"):
        _kernel.clip(x, np.zeros(6, dtype=np.float32), np.ones(6), np.empty(6))
    with pytest.raises(TypeError, match="clip"):
        _kernel.clip(x, x)  # type: ignore[call-arg]
    with pytest.raises(TypeError, match="writable"):
        ro = np.zeros(6)
        ro.setflags(write=False)
        _kernel.clip(x, np.zeros(6), np.ones(6), ro)
    with pytest.raises(ValueError, match="state must hold 16 float64"):
        _kernel.StepKernel(
            np.zeros(3), *(np.zeros(40) for _ in range(5)), 12, *(np.zeros(3) for _ in range(4))
        )
    with pytest.raises(ValueError, match="bad sizes"):
        _kernel.StepKernel(*(np.zeros(3) for _ in range(6)), 12, *(np.zeros(3) for _ in range(4)))
    bare = _kernel.StepKernel.__new__(_kernel.StepKernel)  # __init__ never ran: no buffers to read
    for call in (lambda: bare.prepare(x, x, 0.0, 0.0, 0.0, True), lambda: bare.fill(np.eye(6)), bare.hf):
        with pytest.raises(RuntimeError, match="not initialised"):
            call()


@needs_kernel
def test_clip_is_numpys_clip_bit_for_bit():
    from qpflip.servo import _kernel

    rng = np.random.default_rng(0)
    special = np.array([0.0, -0.0, np.nan, np.inf, -np.inf, 1e-310])
    for _ in range(200):
        x, lo, hi = (rng.choice(np.concatenate([rng.normal(size=6), special]), 6) for _ in range(3))
        want = np.clip(x, lo, hi)
        before = x.copy()
        got = _kernel.clip(x, lo, hi, np.empty(6))
        assert _bits(got) == _bits(want), (x, lo, hi)
        assert _bits(x) == _bits(before)  # x is only read


def test_compiled_true_without_the_kernel_says_how_to_build_it(ur5_config, monkeypatch):
    monkeypatch.setattr(qp, "_kernel", None)
    with pytest.raises(RuntimeError, match="pip install -e"):
        QPServo(ur5_config, compiled=True)
    servo = QPServo(ur5_config)  # the default falls back to the pure-Python path
    assert not servo.compiled
    qd, diag = servo.step(ur5_config.q_nominal, np.zeros(6), TaskReferences(0.01, 0.0, 0.0))
    assert diag.status == "ok" and np.all(np.isfinite(qd))


@needs_kernel
def test_the_rows_that_may_bind_get_the_same_bits_on_both_paths(pair, ur5_config):
    """``ConstraintStack._update_near`` compiled (RowKernel) and in Python, on random exact values:
    rooms above, inside and past the margin, boxes of either sign, capped and uncapped rows, rows
    that cannot bind, bind, or conflict. Same G, h, room, active rows and conflicts, bit for bit."""
    import copy

    from qpflip.servo.constraints import ConstraintStack

    base = pair[0].constraints
    assert base is not None
    rng = np.random.default_rng(11)
    constraints = [copy.copy(c) for c in base.constraints]
    for c in constraints[::3]:
        c.speed = float("inf")  # some rows without an approach-speed cap
    lim, dt = ur5_config.limits, ur5_config.period
    stacks = [ConstraintStack(constraints, lim, dt, compiled=flag) for flag in (True, False)]
    assert stacks[0]._row_kernel is not None and stacks[1]._row_kernel is None
    m = stacks[0].m
    seen = {"active": 0, "conflict": 0, "inactive": 0}
    for _ in range(400):
        scale = 10.0 ** rng.uniform(-6, -1)
        c = np.array([con.margin for con in constraints]) + scale * rng.normal(size=m)
        g = rng.normal(size=(m, 6)) * 10.0 ** rng.uniform(-3, 0)
        g[rng.random((m, 6)) < 0.1] = -0.0
        mid = rng.uniform(-1.0, 1.0, 6) * lim.velocity_max * rng.choice([0.0, 0.5, 1.2])
        half = rng.uniform(0.0, 1.0, 6) * lim.velocity_max
        lb, ub = mid - half, mid + half
        near = sorted(rng.choice(m, size=rng.integers(1, m + 1), replace=False).tolist())
        out = []
        for stack in stacks:
            stack._clear()
            stack.room[:] = 0.0
            got = stack._update_near(c.copy(), g.copy(), lb, ub, list(near))
            out.append(
                (
                    got,
                    _bits(stack.G),
                    _bits(stack.h),
                    _bits(stack.room),
                    stack.active.tobytes(),
                    stack.conflicts,
                )
            )
        assert out[0] == out[1], (c, g, lb, ub, near)
        seen["active"] += int(stacks[0].active.sum())
        seen["conflict"] += len(stacks[0].conflicts)
        seen["inactive"] += len(near) - int(stacks[0].active.sum())
    assert all(v > 20 for v in seen.values()), seen  # every branch was taken


@needs_kernel
def test_the_row_kernel_checks_its_arguments():
    from qpflip.servo import _kernel

    z = np.zeros(3)

    def row_kernel(G=np.zeros(18), dt=0.008, fractions=np.ones(2), weights=np.zeros(6)):
        return _kernel.RowKernel(
            z,
            z,
            z,
            G,
            np.zeros(3),
            np.zeros(3),
            dt,
            1.0,
            z,
            z,
            z,
            z,
            np.zeros(18),
            fractions,
            weights,
            True,
            1.1,
            1.0,
        )

    with pytest.raises(ValueError, match="G must hold 18 float64"):
        row_kernel(G=np.zeros(6))
    with pytest.raises(ValueError, match="bad RowKernel"):
        row_kernel(dt=0.0)
    with pytest.raises(ValueError, match="bad RowKernel: 3 rows, 0 fractions"):
        row_kernel(fractions=np.zeros(0))
    with pytest.raises(ValueError, match="weights must hold 6"):
        row_kernel(weights=np.zeros(5))
    bare = _kernel.RowKernel.__new__(_kernel.RowKernel)  # __init__ never ran
    with pytest.raises(RuntimeError, match="not initialised"):
        bare.screen(z, np.zeros(18), np.zeros(6), np.ones(6))
    with pytest.raises(RuntimeError, match="not initialised"):
        bare.near(z, np.zeros(18), z, np.zeros(6), np.ones(6), [0])
    kernel = row_kernel()
    with pytest.raises(ValueError, match="c must hold 3"):
        kernel.screen(np.zeros(4), np.zeros(18), np.zeros(6), np.ones(6))
    with pytest.raises(IndexError, match="row 3 out of range"):
        kernel.near(z, np.zeros(18), z, np.zeros(6), np.ones(6), [3])
    with pytest.raises(TypeError, match="list of row indices"):
        kernel.near(z, np.zeros(18), z, np.zeros(6), np.ones(6), (0,))
    with pytest.raises(ValueError, match="g must hold 18"):
        kernel.near(z, np.zeros(6), z, np.zeros(6), np.ones(6), [0])


@needs_kernel
def test_the_rows_exact_evaluation_gives_the_same_bits_on_both_paths(pair, ur5_config):
    """``ConstraintStack._evaluate`` after the exact values, compiled (RowKernel.screen, then
    near) and in Python, on random values: far rows (a new activation test: its delta and
    weights), near rows, no test possible, capped and uncapped rows, NaN values. Same result,
    room, weights, delta2, rows and conflicts, bit for bit."""
    import copy

    from qpflip.servo.constraints import ConstraintStack

    base = pair[0].constraints
    assert base is not None
    rng = np.random.default_rng(5)
    lim, dt = ur5_config.limits, ur5_config.period
    outcomes = {"near": 0, "test": 0, "none": 0}
    for capped in (True, False):
        constraints = [copy.copy(c) for c in base.constraints]
        for c in constraints:
            c.speed = 0.05 if capped else float("inf")  # [m/s] approach-speed caps, or none
        stacks = [ConstraintStack(constraints, lim, dt, compiled=flag) for flag in (True, False)]
        assert stacks[0]._row_kernel is not None and stacks[1]._row_kernel is None
        assert stacks[0]._capped == capped
        m = stacks[0].m
        for _ in range(300):
            mode = rng.choice(["mixed", "far", "edge"])
            g = rng.normal(size=(m, 6)) * 10.0 ** rng.uniform(-4, 0)
            box = rng.uniform(0.0, 1.0, 6) * lim.velocity_max * rng.choice([1e-3, 0.1, 1.0])
            lb, ub = -box * rng.uniform(0.5, 1.5, 6), box
            if mode == "mixed":  # rooms of either sign, from 1e-7 to 1
                X = 10.0 ** rng.uniform(-7, 0, m) * rng.choice([1.0, 1.0, 1.0, -1.0], m)
            else:  # every row's room above what braking from the box's fastest approach needs
                st = stacks[1]
                rate = np.abs(g) @ np.maximum(-lb, ub)
                w = 2.0 * (1.0 + 1e-6) * rate + st._a_dt
                X = w * w / st._eight_a * rng.uniform(1.0 + 1e-9, 1e3 if mode == "far" else 1.0 + 1e-6, m)
            c = stacks[0]._x_offset + X
            if rng.random() < 0.05:
                c[rng.integers(m)] = np.nan
            q = rng.normal(size=6)
            out = []
            for stack in stacks:
                stack.exact_values = lambda robot, J, c=c, g=g: (c.copy(), g.copy())  # type: ignore[method-assign]
                stack._delta2, stack._weights[:] = 0.25, 7.0  # a previous test, to be replaced
                got = stack._evaluate(None, None, q, lb, ub)  # type: ignore[arg-type]
                out.append(
                    (
                        got,
                        _bits(stack.room),
                        _bits(stack._weights),
                        stack._delta2,
                        _bits(stack.G),
                        _bits(stack.h),
                        stack.active.tobytes(),
                        stack.conflicts,
                        _bits(stack._q_ref),
                    )
                )
            assert out[0] == out[1], (capped, c, g, lb, ub)
            near, delta2 = stacks[0]._row_kernel.screen(c, g, lb, ub)
            outcomes["near" if near else "test" if delta2 >= 0.0 else "none"] += 1
    assert all(v > 10 for v in outcomes.values()), outcomes


@needs_kernel
def test_the_rows_deliverable_deceleration_gives_the_same_bits_on_both_paths(ur5_config):
    """``ConstraintStack._deliverable_deceleration`` compiled (RowKernel.brake, brake_drift) and in
    Python, on random states: joints free and braking toward their limits, either sign of g qd,
    the drift skipped and computed, NaN gradients. Same a_eff, bit for bit."""
    from qpflip.servo.qp import QPServo

    stacks = [QPServo(ur5_config, compiled=flag).constraints for flag in (True, False)]
    assert stacks[0] is not None and stacks[1] is not None
    assert stacks[0]._row_kernel is not None and stacks[1]._row_kernel is None
    robot = QPServo(ur5_config).robot
    rng = np.random.default_rng(4)
    lim = ur5_config.limits
    lo, hi = lim.q_min + lim.position_margin, lim.q_max - lim.position_margin
    m = stacks[0].m
    seen = {"held": 0, "floor": 0, "full": 0}
    drifts = [0, 0]
    for k, stack in enumerate(stacks):
        real = stack.drift

        def counted(*args, k=k, real=real):
            drifts[k] += 1
            return real(*args)

        stack.drift = counted  # type: ignore[method-assign]
    for _ in range(400):
        q = rng.uniform(lo, hi)
        edge = rng.random(6) < 0.3  # some joints near a limit
        near_limit = np.where(rng.random(6) < 0.5, lo + 0.05 * rng.random(6), hi - 0.05 * rng.random(6))
        q = np.where(edge, near_limit, q)
        qd = rng.uniform(-1.0, 1.0, 6) * lim.velocity_max * rng.choice([0.01, 0.3, 1.0])
        J = robot.jacobian_unchecked(q)
        c, g = stacks[1].exact_values(robot, J)
        c, g = c.copy(), g * rng.choice([1.0, 0.1, 0.01])
        if rng.random() < 0.03:
            g[rng.integers(m), rng.integers(6)] = np.nan
        near = sorted(rng.choice(m, size=rng.integers(1, m + 1), replace=False).tolist())
        out = []
        for stack in stacks:
            stack._qd_prev = qd
            stack._decel_now[:] = -1.0
            stack._deliverable_deceleration(robot, q, c, g, near)
            out.append(stack._decel_now.tobytes())
        assert out[0] == out[1]
        a = stacks[1]._decel_now
        toward = np.where(qd > 0.0, hi - q, q - lo)
        seen["held"] += bool(((qd != 0.0) & (toward < stacks[1]._held_reach)).any())
        seen["floor"] += bool((a == stacks[1]._decel_floor).any())
        seen["full"] += bool((a == stacks[1]._decel_max).any())
    assert min(seen.values()) > 20, seen
    assert drifts[0] == drifts[1] and 20 < drifts[0] < 380, drifts  # the drift both skipped and run


def test_the_stopping_check_gives_the_same_decisions_on_both_paths(ur5_config):
    """``StoppingCheck`` compiled (StopKernel) and in Python, on random states among random planes
    near the points, random commands (at rest, slow, at the caps, not finite): the same vertices
    bit for bit, the same far, box and scan results, the same decisions and failed rows."""
    from dataclasses import replace

    from qpflip.app.stress import _plane_candidates
    from qpflip.servo.constraints import ConstraintStack, make_constraint
    from qpflip.servo.robot import FingerRobot
    from qpflip.servo.stopping import StoppingCheck

    base = _plane_candidates(ur5_config)
    robot = FingerRobot(base)
    lim = base.limits
    rng = np.random.default_rng(7)
    seen = {"far": 0, "box": 0, "refined": 0, "rejected": 0, "accepted": 0}
    for trial in range(300):
        period = (0.008, 0.002)[trial % 2]
        q = rng.uniform(lim.q_min + 0.1, lim.q_max - 0.1)
        planes = []
        for j in range(4):
            c = base.constraints[int(rng.integers(len(base.constraints)))]
            n = rng.normal(size=3)
            n /= np.linalg.norm(n)
            p = robot.frame_positions(q, [robot.constraint_frames[c.name]])[0]
            name = f"{c.name}#{j}"
            robot.constraint_frames[name] = robot.constraint_frames[c.name]
            start = rng.choice([rng.uniform(-0.01, 0.0), rng.uniform(0.0, 0.05), rng.uniform(0.05, 0.5)])
            planes.append(replace(c, name=name, normal=tuple(n.tolist()), offset=float(n @ p - start)))
        stack = ConstraintStack([make_constraint(c, robot) for c in planes], lim, period)
        checks = [StoppingCheck(stack, lim, period, compiled=flag) for flag in (True, False)]
        assert checks[0].compiled and not checks[1].compiled
        v = rng.uniform(-1, 1, 6) * lim.velocity_max * rng.choice([0.0, 0.02, 0.3, 1.0])
        if rng.random() < 0.03:
            v[rng.integers(6)] = rng.choice([np.nan, np.inf])
        _, J = robot.kinematics(q)
        c, g = (x.copy() for x in stack.exact_values(robot, J))
        stack.c_ref[:] = c + rng.uniform(-0.01, 0.01, len(planes))
        stack.q_ref[:] = q + rng.uniform(-0.01, 0.01, 6)
        out = []
        for check in checks:
            n = check._vertices(v)
            D = check._D[: max(n, 0)].tobytes()
            far = check.far(q, v) if n >= 0 else None
            box = check._box(c, g, v, check._D[n - 1]) if n > 0 else None
            scans = []
            for s in range(0, max(n, 0), 3):
                phase = np.where(c >= 0.0, 1.0, 0.0)
                first = check._scan(c, g, v, phase, n, s, check._D[s - 1] if s else np.zeros(6))
                scans.append((first, phase.tobytes()))
            holds = check.holds(robot, q, v, c, g)
            out.append((n, D, far, box, scans, holds, check.failed, check.checks, check.rejections))
        assert out[0] == out[1], (trial, out)
        seen["far"] += bool(out[0][2])
        seen["box"] += bool(out[0][3])
        seen["refined"] += out[0][3] is False and out[0][5]
        seen["rejected"] += not out[0][5]
        seen["accepted"] += out[0][5]
    assert min(seen.values()) >= 10, seen


@needs_kernel
def test_the_stop_kernel_checks_its_arguments():
    from qpflip.servo._kernel import StopKernel

    a_dt, lip, lam, D = np.full(6, 0.01), np.ones((2, 6)), np.ones((2, 6, 6)), np.zeros((5, 6))
    with pytest.raises(RuntimeError, match="not initialised"):
        StopKernel.__new__(StopKernel).vertices(np.zeros(6))
    with pytest.raises(ValueError, match="bad StopKernel"):
        StopKernel(a_dt, 0.0, lip, lam, D)
    with pytest.raises(ValueError, match="Lambda must hold"):
        StopKernel(a_dt, 0.01, lip, np.ones((2, 6, 5)), D)
    kernel = StopKernel(a_dt, 0.01, lip, lam, D)
    with pytest.raises(RuntimeError, match="already initialised"):
        kernel.__init__(a_dt, 0.01, lip, lam, D)
    assert kernel.vertices(np.full(6, np.nan)) == -1
    assert kernel.vertices(np.full(6, 0.1)) == -1  # 10 vertices: past the buffer's 5
    assert kernel.vertices(np.full(6, 0.025)) == 3
    assert np.allclose(D[:3, 0], [0.025 * 0.01, 0.04 * 0.01, 0.045 * 0.01])
    with pytest.raises(ValueError, match="c must hold"):
        kernel.box(np.ones(3), np.ones((2, 6)), np.ones(6), np.ones(6))
    with pytest.raises(ValueError, match="scan: start"):
        kernel.scan(np.ones(2), np.ones((2, 6)), np.ones(6), np.ones(2), 4, 3, np.zeros(6))
    with pytest.raises(TypeError, match="phase must be a C-contiguous, writable"):
        kernel.scan(np.ones(2), np.ones((2, 6)), np.ones(6), np.ones(2)[::-1], 0, 3, np.zeros(6))
    with pytest.raises(TypeError, match="far"):
        kernel.far(np.ones(6))
