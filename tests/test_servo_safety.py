"""Safety as a property: random states and references, violations counted, zero is the only pass."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from qpflip.app.stress import StressConfig, check_command, run_stress
from qpflip.servo.baseline import PseudoInverseServo
from qpflip.servo.qp import QPServo
from qpflip.servo.tasks import TaskReferences

NOMINAL = np.array([0.01, 0.01, 0.1])


@pytest.fixture(scope="module")
def servo(ur5_config, ur5_robot):
    return QPServo(ur5_config, robot=ur5_robot)


def reference_strategy():
    scale = st.floats(-3.0, 3.0).map(lambda e: 10.0**e)  # 1e-3 .. 1e3 times nominal
    sign = st.sampled_from([-1.0, 1.0])
    comp = st.tuples(scale, sign).map(lambda t: t[0] * t[1])
    return st.tuples(comp, comp, comp).map(lambda c: TaskReferences(*(np.array(c) * NOMINAL).tolist()))


@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    u=st.lists(st.floats(-0.05, 1.05), min_size=6, max_size=6),
    v=st.lists(st.floats(-1.0, 1.0), min_size=6, max_size=6),
    refs=reference_strategy(),
)
def test_every_command_respects_velocity_acceleration_and_position(servo, ur5_config, u, v, refs):
    """From any state (inside, at or beyond the limits; moving up to the cap), one command."""
    lim = ur5_config.limits
    q = lim.q_min + np.array(u) * (lim.q_max - lim.q_min)
    qd_prev = np.array(v) * lim.velocity_max
    qd, _ = servo.step(q, qd_prev, refs)
    violations = check_command(ur5_config, q, qd_prev, qd)
    assert {k: int(m.sum()) for k, m in violations.items()} == dict.fromkeys(violations, 0)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    u=st.lists(st.floats(0.0, 1.0), min_size=6, max_size=6),
    refs=st.lists(reference_strategy(), min_size=1, max_size=8),
    hold=st.integers(1, 60),
)
def test_closed_loop_from_rest_never_leaves_the_margin_box(servo, ur5_config, u, refs, hold):
    """Recursive feasibility: any reference sequence, 240 cycles, the joints stay within margin."""
    lim = ur5_config.limits
    q_lo, q_hi = lim.q_min + lim.position_margin, lim.q_max - lim.position_margin
    q = q_lo + np.array(u) * (q_hi - q_lo)
    qd = np.zeros(6)
    count = 0
    for k in range(240):
        r = refs[(k // hold) % len(refs)]
        qd_new, _ = servo.step(q, qd, r)
        count += sum(int(m.sum()) for m in check_command(ur5_config, q, qd, qd_new).values())
        q, qd = q + qd_new * ur5_config.period, qd_new
        count += int(np.sum((q < q_lo - 1e-9) | (q > q_hi + 1e-9)))
    assert count == 0


def test_stress_episodes_count_zero_violations(ur5_config):
    report = run_stress(ur5_config, StressConfig(episodes=40, steps=250, seed=7))
    assert report.cycles == 40 * 250
    assert report.violations == dict.fromkeys(report.violations, 0)
    assert report.conflict_cycles > 0  # the mix does include conflicting start states
    assert report.nonfinite_reference_cycles > 0
    assert report.worst_margin >= ur5_config.limits.position_margin - 1e-9


def test_stress_check_detects_a_violating_servo(ur5_config):
    """The checker can fail: feed it commands from the unconstrained baseline."""
    baseline = PseudoInverseServo(ur5_config)
    q, qd_prev = ur5_config.q_nominal.copy(), np.zeros(6)
    qd = baseline.step(q, TaskReferences(10.0, 10.0, 100.0))
    masks = check_command(ur5_config, q, qd_prev, qd)
    assert masks["velocity"].any() and masks["acceleration"].any()


@pytest.mark.parametrize("period", [0.008, 0.002])
def test_driving_a_joint_into_its_limit_stops_it_at_the_margin(ur5_config, period):
    """A constant rotation reference for 10 s: the QP stops the wrist at its margin,
    decelerating within a_max; the paper's unconstrained servo breaks the limit."""
    config = ur5_config.with_period(period)
    lim = config.limits
    refs = TaskReferences(omega_x=0.5)  # keeps rotating the finger about x_F
    steps = int(10.0 / period)
    qp = QPServo(config)
    baseline = PseudoInverseServo(config)
    q = config.q_nominal.copy()
    qd = np.zeros(6)
    q_base = config.q_nominal.copy()
    a_dt = lim.acceleration_max * period
    max_jump = 0.0
    base_broke = False
    for _ in range(steps):
        qd_new, _ = qp.step(q, qd, refs)
        max_jump = max(max_jump, float(np.max(np.abs(qd_new - qd) / a_dt)))
        q, qd = q + qd_new * period, qd_new
        q_base = q_base + baseline.step(q_base, refs) * period
        base_broke |= bool(np.any((q_base < lim.q_min) | (q_base > lim.q_max)))
    q_lo, q_hi = lim.q_min + lim.position_margin, lim.q_max - lim.position_margin
    at_limit = np.minimum(q - q_lo, q_hi - q) < 1e-3
    assert at_limit.any(), "the reference should drive some joint to its limit"
    assert np.all(q >= q_lo - 1e-9) and np.all(q <= q_hi + 1e-9)
    assert np.all(np.abs(qd[at_limit]) < 1e-6)  # stopped there
    assert max_jump <= 1.0 + 1e-9  # never a velocity jump beyond a_max * dt
    assert base_broke, "the unconstrained baseline should break a joint limit"
