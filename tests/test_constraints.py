"""Cartesian constraints: robot-file validation, solvers with rows, exact-kinematics safety
(properties and a closed-loop drive into the table), fast path unchanged, conflict reports."""

from __future__ import annotations

import copy
import tomllib
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from qpflip.app.stress import PlaneStressConfig, _plane_candidates, check_command, run_plane_stress
from qpflip.config import ROBOTS_DIR, parse_robot_config
from qpflip.errors import ConfigError
from qpflip.servo.baseline import PseudoInverseServo
from qpflip.servo.qp import QPServo
from qpflip.servo.robot import FingerRobot
from qpflip.servo.solvers import make_solver
from qpflip.servo.tasks import TaskReferences

DOC = tomllib.loads((ROBOTS_DIR / "ur5.toml").read_text())
TABLE_Z, TABLE_MARGIN = 0.2479, 0.005


def _doc_with(constraints):
    doc = copy.deepcopy(DOC)
    doc["constraints"] = constraints
    return doc


@pytest.mark.parametrize(
    "table, message",
    [
        ({"kind": "wall", "normal": [0, 0, 1], "offset": 0.0}, "kind must be one of"),
        ({"kind": "halfspace", "normal": [0, 0, 0], "offset": 0.0}, "non-zero"),
        ({"kind": "halfspace", "normal": [0, float("nan"), 1], "offset": 0.0}, "finite"),
        ({"kind": "halfspace", "normal": [0, 0, 1], "offset": float("nan")}, "finite number"),
        ({"kind": "halfspace", "normal": [0, 0, 1]}, "missing 'offset'"),
        ({"kind": "halfspace", "normal": [0, 0, 1], "offset": 0.0, "margn": 0.1}, "unknown key"),
        ({"kind": "halfspace", "normal": [0, 0, 1], "offset": 0.0, "margin": -1.0}, "margin must be >= 0"),
        ({"kind": "tilt_cone", "normal": [0, 0, -1], "offset": 0.1, "margin": 0.2}, "half-angle"),
        ({"kind": "tilt_cone", "frame": "tool0", "normal": [0, 0, -1], "offset": 1.0}, "finger axis"),
        ({"kind": "halfspace", "normal": [0, 0, 1], "offset": 0.0, "speed": 0.0}, "speed"),
    ],
)
def test_bad_constraint_tables_fail_with_a_clear_error(table, message):
    with pytest.raises(ConfigError, match=message):
        parse_robot_config(_doc_with([table]))


def test_unknown_frame_is_named_when_the_kinematics_is_built():
    table = {"kind": "halfspace", "frame": "nose", "normal": [0, 0, 1], "offset": 0.0}
    config = parse_robot_config(_doc_with([table]))
    with pytest.raises(ConfigError, match="unknown frame 'nose'"):
        FingerRobot(config)


def test_defaults_expand_to_every_listed_point(ur5_config):
    names = [c.name for c in ur5_config.constraints]
    for point in ("finger", "pad_corner_0", "pad_corner_3", "tool0", "wrist_1_joint", "elbow_joint"):
        assert f"table@{point}" in names
    assert "book_depth@finger" in names
    assert all(np.isclose(np.linalg.norm(c.normal), 1.0) for c in ur5_config.constraints)


@pytest.mark.parametrize("name", ["daqp", "osqp", "proxqp", "qpsolvers:daqp"])
def test_solvers_agree_with_inequality_rows(name):
    rng = np.random.default_rng(2)
    A = rng.normal(size=(6, 6))
    H, f = A @ A.T + np.eye(6), rng.normal(size=6)
    lb, ub = -np.ones(6), np.ones(6)
    G = rng.normal(size=(3, 6))
    h = np.array([-0.3, 0.2, 0.1])
    solver = make_solver(name, 6)
    for _ in range(3):  # persistent: the second and third calls update the workspace
        res = solver.solve(H, f, G, h, lb, ub)
        assert res.ok
        x = res.x
        assert np.all(G @ x <= h + 1e-6) and np.all((x >= lb - 1e-6) & (x <= ub + 1e-6))
        ref = make_solver("daqp", 6).solve(H, f, G, h, lb, ub).x
        assert np.allclose(x, ref, atol=1e-5)
        box = solver.solve(H, f, np.zeros((0, 6)), np.zeros(0), lb, ub)  # the box workspace too
        assert box.ok and np.any(G @ box.x > h + 1e-6)


def test_far_planes_leave_the_box_qp_bit_identical(ur5_config, ur5_robot):
    """The fast path: no row can bind, so the step is the joint-limits-only QP, to the bit."""
    plain = QPServo(ur5_config.with_constraints(()), robot=ur5_robot.clone())
    constrained = QPServo(ur5_config, robot=ur5_robot.clone())
    q, qd = ur5_config.q_nominal + 0.05, np.zeros(6)
    refs = TaskReferences(0.01, -0.01, 0.05)  # away from the book: no row near
    for _ in range(50):
        a, da = plain.step(q, qd, refs)
        b, db = constrained.step(q, qd, refs)
        assert np.array_equal(a, b) and db.status == "ok" and len(db.binding) == 6
        q, qd = q + a * ur5_config.period, a


@pytest.mark.parametrize("period", [0.008, 0.002])
def test_driving_the_pad_into_the_table_stops_it_at_the_margin(ur5_config, ur5_robot, period):
    """References press down at full speed for 2 s: the QP stops the pad at the table plane plus
    its margin (exact kinematics); the paper's unconstrained servo goes through the table."""
    table = tuple(c for c in ur5_config.constraints if c.name.startswith("table@"))
    config = ur5_config.with_constraints(table).with_period(period)
    refs = TaskReferences(v_v=1.0)  # +z_F presses: straight down, far beyond the caps
    qp = QPServo(config, robot=ur5_robot.clone())
    baseline = PseudoInverseServo(config, robot=ur5_robot.clone())
    checker = qp.robot.clone()
    pad = [qp.robot.constraint_frames[c.name] for c in table if "finger" in c.name or "pad_corner" in c.name]
    q, qd, q_base = config.q_nominal.copy(), np.zeros(6), config.q_nominal.copy()
    lowest, base_lowest, bound = np.inf, np.inf, False
    for _ in range(int(1.0 / period)):
        qd_new, diag = qp.step(q, qd, refs)
        assert not any(m.any() for m in check_command(config, q, qd, qd_new).values())
        bound |= any(b.startswith("table@") and b.endswith(":plane") for b in diag.binding)
        q, qd = q + qd_new * period, qd_new
        lowest = min(lowest, float(checker.frame_positions(q, pad)[:, 2].min()))
        q_base = q_base + baseline.step(q_base, refs) * period
        base_lowest = min(base_lowest, float(checker.frame_positions(q_base, pad)[:, 2].min()))
    assert bound, "the table rows should have bound"
    assert lowest >= TABLE_Z + TABLE_MARGIN - 1e-9  # never into the margin, let alone the table
    assert lowest <= TABLE_Z + TABLE_MARGIN + 2e-3  # and stopped at it, not far above
    z_end = checker.frame_positions(q, pad)[:, 2]
    z_next = checker.frame_positions(q + qd * period, pad)[:, 2]
    assert np.max(np.abs(z_next - z_end)) / period < 1e-3  # stopped there (along the normal, < 1 mm/s)
    assert base_lowest < TABLE_Z, "the unconstrained baseline should go through the table"


@pytest.fixture(scope="module")
def candidates(ur5_config):
    config = _plane_candidates(ur5_config)
    return config, FingerRobot(config)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    u=st.lists(st.floats(0.0, 1.0), min_size=6, max_size=6),
    v=st.lists(st.floats(-1.0, 1.0), min_size=6, max_size=6),
    point=st.integers(0, 9),
    normal=st.lists(st.floats(-1.0, 1.0), min_size=3, max_size=3).filter(lambda n: np.linalg.norm(n) > 0.1),
    start=st.floats(-0.02, 0.05),
    scale=st.floats(-3.0, 3.0),
    period=st.sampled_from([0.008, 0.002]),
)
def test_one_command_never_crosses_nor_deepens(candidates, u, v, point, normal, start, scale, period):
    """From any state the servo could be in (moving, as its own commands leave it: the braking
    row satisfied) or at rest anywhere, also on or past the plane: one command, exact kinematics."""
    base, robot = candidates
    lim = base.limits
    q = lim.q_min + lim.position_margin + np.array(u) * (lim.q_max - lim.q_min - 2 * lim.position_margin)
    c = base.constraints[point]
    n = np.array(normal) / np.linalg.norm(normal)
    p0 = robot.frame_positions(q, [robot.constraint_frames[c.name]])[0]
    plane = replace(c, normal=tuple(n.tolist()), offset=float(n @ p0 - start), margin=0.01)
    config = base.with_constraints((plane,)).with_period(period)
    servo = QPServo(config, robot=robot, solver="daqp")
    qd_prev = np.zeros(6)
    if start > 0.01 + 0.04:  # far enough to start moving: take the servo's own commands there
        for _ in range(5):
            qd_prev, _ = servo.step(q, qd_prev, TaskReferences(*(np.array(v[:3]) * 10.0**scale * 0.01)))
    refs = TaskReferences(*(np.array(v[3:]) * 10.0**scale * np.array([0.01, 0.01, 0.1])))
    qd, diag = servo.step(q, qd_prev, refs)
    assert not any(m.any() for m in check_command(config, q, qd_prev, qd).values())
    before = servo.constraints.values(robot, q)[0]
    after = servo.constraints.values(robot, q + qd * period)[0]
    if before >= 0.0:
        assert after >= -1e-9, diag  # the stress counts' tolerance: 1 nm
    else:
        assert after >= before - 1e-9, diag


@pytest.mark.parametrize("solver", ["daqp", "osqp", "proxqp"])
def test_plane_stress_counts_zero(ur5_config, solver):
    report = run_plane_stress(ur5_config, PlaneStressConfig(episodes=3, steps=200, seed=5), solver=solver)
    assert report.cycles == 600
    assert report.violations == dict.fromkeys(report.violations, 0)
    assert report.binding_cycles > 0


def test_a_conflict_is_reported_and_resolved_without_raising(ur5_config, ur5_robot):
    """Full speed down toward a plane 1 mm under the pad: no command within the caps can stop in
    time. The step reports which row and by how much, and brakes as hard as the box allows (the
    stopping check's fallback: no path from this state, which the servo did not command, stops)."""
    robot = ur5_robot.clone()
    q = ur5_config.q_nominal.copy()
    _, J = robot.kinematics(q)
    down = np.linalg.solve(J, np.array([0.0, 0.0, 0.25, 0.0, 0.0, 0.0]))  # +z_F: down at 0.25 m/s
    pad_z = robot.finger_pose(q).translation[2]
    table = next(c for c in ur5_config.constraints if c.name == "table@finger")
    plane = replace(table, offset=pad_z - 0.0012, margin=0.001)
    config = ur5_config.with_constraints((plane,))
    servo = QPServo(config, robot=robot)
    qd, diag = servo.step(q, down, TaskReferences(v_v=0.25))
    assert diag.status == "stopping"
    (conflict,) = diag.constraint_conflicts
    assert conflict.name == "table@finger" and conflict.shortfall > 0 and conflict.depth > 0
    assert "table@finger:conflict" in diag.binding and "table@finger:stopping" in diag.binding
    assert np.array_equal(qd, np.clip(0.0, *servo.box.copy_bounds()))
    rate = (J @ qd)[2]
    assert rate < 0.25  # braking along the normal
    assert not any(m.any() for m in check_command(config, q, down, qd).values())


def test_vectorised_rows_equal_each_constraints_own_evaluation(ur5_config):
    """The stack's one-product evaluation of every half-space (and a tilt cone's own) equals
    each constraint's Pinocchio evaluation, over random configurations, to rounding."""
    cone = replace(
        ur5_config.constraints[0],
        name="cone",
        kind="tilt_cone",
        frame="finger",
        normal=(0.0, 0.0, -1.0),
        offset=1.2,
        margin=0.05,
        point=(0.0, 0.0, 0.0),
    )
    config = ur5_config.with_constraints(ur5_config.constraints + (cone,))
    servo = QPServo(config)
    stack, robot = servo.constraints, servo.robot
    rng = np.random.default_rng(3)
    lim = config.limits
    for _ in range(50):
        q = rng.uniform(lim.q_min, lim.q_max)
        J = robot.jacobian_unchecked(q)
        c, g = stack.exact_values(robot, J)
        for j, con in enumerate(stack.constraints):
            c_j, g_j = con.evaluate(robot, J)
            assert abs(c[j] - c_j) <= 1e-12 and np.max(np.abs(g[j] - g_j)) <= 1e-12, con.name


@pytest.mark.parametrize("period", [0.008, 0.002])
def test_the_activation_test_changes_no_command(ur5_config, period):
    """Pressing down and rubbing toward the table: the servo that skips rows by the activation
    test gives, bit for bit, the commands of one that evaluates every row exactly every cycle."""
    config = ur5_config.with_period(period)
    screened, exact = QPServo(config), QPServo(config)
    q, qd = config.q_nominal.copy(), np.zeros(6)
    steps = int(1.5 / period)
    bound = False
    for k in range(steps):
        refs = TaskReferences(v_t=0.02 * np.sin(3.0 * k * period), v_v=0.05, omega_x=0.1 * np.cos(k * period))
        exact.constraints._delta2 = -1.0  # no activation test: every row exactly, this cycle
        a, da = screened.step(q, qd, refs)
        b, db = exact.step(q, qd, refs)
        assert np.array_equal(a, b) and da.status == db.status and da.binding == db.binding
        bound |= any(x.endswith(":plane") for x in da.binding)
        q, qd = q + a * period, a
    assert bound, "some row should have bound"
    assert exact.constraints.evaluations == steps
    if period == 0.002:  # at 8 ms this trajectory keeps the rows near the table every cycle (the
        # screen brakes with the deceleration floor, docs/servo.md), so only 2 ms skips some
        assert screened.constraints.evaluations < steps


def test_the_planes_rows_are_looser_than_the_margins_and_ask_no_return(ur5_config):
    """``ConstraintStack.plane_rows`` (the elastic QP's hard rows): on random exact values and
    boxes, each active row's plane row has the same G and an h no lower than the margin's row
    (so any command of the rows at the margins keeps it), and past ``c - e2 < 0`` it asks only
    "never deeper" (``h = -e2 / dt``, no return), unless no command in the box meets it."""
    stack = QPServo(ur5_config).constraints
    assert stack is not None
    rng = np.random.default_rng(7)
    lim, dt, m = ur5_config.limits, ur5_config.period, stack.m
    Gp, hp = np.zeros((m, 6)), np.zeros(m)
    seen = {"braking": 0, "never_deeper": 0}
    for _ in range(300):
        c = np.array([con.margin for con in stack.constraints]) + 10.0 ** rng.uniform(-6, -1) * rng.normal(
            size=m
        )
        g = rng.normal(size=(m, 6)) * 10.0 ** rng.uniform(-3, 0)
        mid = rng.uniform(-1.0, 1.0, 6) * lim.velocity_max * rng.choice([0.0, 0.5])
        half = rng.uniform(0.0, 1.0, 6) * lim.velocity_max
        lb, ub = mid - half, mid + half
        stack._clear()
        stack._update_near(c, g, lb, ub, list(range(m)))
        stack.plane_rows(lb, ub, Gp, hp)
        _, _, e2 = stack._near_values
        for j in range(m):
            if not stack.active[j]:
                assert not Gp[j].any() and hp[j] == 1.0
                continue
            assert np.array_equal(Gp[j], stack.G[j])
            assert hp[j] >= stack.h[j] - 1e-9 * (1.0 + abs(stack.h[j]))
            lo = float(np.minimum(Gp[j] * lb, Gp[j] * ub).sum())
            if c[j] - e2[j] < 0.0 and lo < -e2[j] / dt:
                assert hp[j] == pytest.approx(-e2[j] / dt * (2.0 - stack._SAFETY), rel=1e-12)
                seen["never_deeper"] += 1
            elif c[j] - e2[j] >= 0.0:
                seen["braking"] += 1
    assert min(seen.values()) > 20, seen


def test_the_drift_is_the_second_derivative_along_the_velocity(ur5_config):
    """``ConstraintStack.drift`` (a finite difference of g) equals ``n . a_p``, the point's
    acceleration at ``qdd = 0`` from Pinocchio, on random states, and leaves the exact values."""
    import pinocchio as pin

    servo = QPServo(ur5_config)
    stack, robot = servo.constraints, servo.robot
    assert stack is not None
    model, data = robot.model, robot.model.createData()
    rng = np.random.default_rng(2)
    lim = ur5_config.limits
    for _ in range(40):
        q = rng.uniform(lim.q_min, lim.q_max)
        qd = rng.uniform(-1.0, 1.0, 6) * lim.velocity_max
        J = robot.jacobian_unchecked(q)
        c, g = stack.exact_values(robot, J)
        c0, g0 = c.copy(), g.copy()
        got = stack.drift(robot, q, qd, c, g)
        assert np.array_equal(c, c0) and np.array_equal(g, g0)
        pin.forwardKinematics(model, data, q, qd, np.zeros(6))
        for j, con in enumerate(stack.constraints):
            a = pin.getFrameClassicalAcceleration(model, data, con.frame_id, pin.LOCAL_WORLD_ALIGNED).linear
            expected = float(np.asarray(con.normal) @ a)
            assert got[j] == pytest.approx(expected, rel=2e-2, abs=5e-3), con.name


def test_a_joint_braking_at_its_limit_lowers_the_rows_deceleration(ur5_config):
    """A row whose rate rises when a joint slows down gets the floor when that joint is braking
    toward its limit, and its full deceleration when the joint is free (no drift term)."""
    stack = QPServo(ur5_config).constraints
    assert stack is not None
    m, lim = stack.m, ur5_config.limits
    g = np.zeros((m, 6))
    g[:, 1] = 0.5  # the rate -g qd rises as joint 1 (moving up, qd > 0) slows down
    c = np.full(m, 0.1)
    qd = np.zeros(6)
    qd[1] = 0.8
    q = 0.5 * (lim.q_min + lim.q_max)
    stack._qd_prev = qd
    stack._deliverable_deceleration(None, q, c, g, list(range(m)))  # type: ignore[arg-type]
    assert np.array_equal(stack._decel_now, stack._decel_max)
    q[1] = lim.q_max[1] - lim.position_margin - 0.05  # within its braking distance at 0.8 rad/s
    stack._deliverable_deceleration(None, q, c, g, list(range(m)))  # type: ignore[arg-type]
    assert np.array_equal(stack._decel_now, stack._decel_floor)


def test_plane_stress_episode_that_crossed_before_the_deliverable_deceleration(ur5_config):
    """Seed 2's seventh episode: a wrist origin that the braking at the configured 0.5 m/s^2 took
    past its plane (1 crossing, 8 deeper steps before this fix; docs/benchmarks.md)."""
    report = run_plane_stress(ur5_config, PlaneStressConfig(episodes=7, steps=400, seed=2))
    assert report.cycles == 2800
    assert report.violations == dict.fromkeys(report.violations, 0)
    assert report.violating_episodes == 0 and "episodes with a violation: 0 of 7" in report.summary()


def test_the_plane_stress_counts_the_episodes_with_a_violation(ur5_config, monkeypatch):
    """``violating_episodes`` counts episodes, not cycles: a check that flags the first cycle of
    every other episode gives half the episodes."""
    import qpflip.app.stress as stress

    calls = {"n": 0}
    real = stress.check_command

    def flag_some(config, q, qd_prev, qd, tol):
        out = real(config, q, qd_prev, qd, tol)
        calls["n"] += 1
        if calls["n"] % 100 == 1 and (calls["n"] // 100) % 2 == 0:  # cycle 0 of episodes 0, 2, ...
            out["velocity"] = out["velocity"] | True
        return out

    monkeypatch.setattr(stress, "check_command", flag_some)
    report = run_plane_stress(ur5_config, PlaneStressConfig(episodes=4, steps=100, seed=1))
    assert report.violations["velocity"] == 2 * 6 and report.violating_episodes == 2
    assert report.violating_episode_ids == [0, 2]
    assert "episodes with a violation: 2 of 4 (episode 0, 2;" in report.summary()
