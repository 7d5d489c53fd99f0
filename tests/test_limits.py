"""The discrete braking bound and the limit box, checked against brute-force simulation."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from qpflip.config import load_robot_config
from qpflip.servo.limits import JointVelocityBox, braking_velocity


def stopping_distance(v: float, a: float, dt: float) -> float:
    """Distance covered holding v for one period, then braking by a*dt each period (brute force)."""
    d = 0.0
    while v > 0:
        d += v * dt
        v -= a * dt
    return d


def stopping_distances(v: np.ndarray, a: float, dt: float) -> np.ndarray:
    """``stopping_distance`` of every entry of ``v`` at once: the same float operations in the same
    order per entry (an entry stops adding once it is no longer positive), so the same distances."""
    d = np.zeros_like(v)
    v = v.copy()
    moving = v > 0
    while moving.any():
        d[moving] += v[moving] * dt
        v[moving] -= a * dt
        moving &= v > 0
    return d


@settings(max_examples=300, deadline=None)
@given(d=st.floats(0.0, 2.0), a=st.floats(0.5, 40.0), dt=st.sampled_from([0.002, 0.008]))
def test_braking_bound_always_stops_in_time(d, a, dt):
    v = float(braking_velocity(np.array([d]), np.array([a]), dt)[0])
    assert v >= 0.0
    assert stopping_distance(v, a, dt) <= d * (1 + 1e-12) + 1e-15


@settings(max_examples=300, deadline=None)
@given(d=st.floats(0.0, 2.0), a=st.floats(0.5, 40.0), dt=st.sampled_from([0.002, 0.008]))
def test_braking_bound_is_recursively_feasible(d, a, dt):
    """After moving at the bound for one period, bound - a dt is still allowed (so the boxes meet)."""
    v = float(braking_velocity(np.array([d]), np.array([a]), dt)[0])
    v_next = float(braking_velocity(np.array([d - v * dt]), np.array([a]), dt)[0])
    assert v_next >= v - a * dt - 1e-12


def test_braking_bound_is_not_overly_conservative():
    """Within one braking step of the exact bound (brute-force search over a 1e-4 grid)."""
    a, dt = 4.0, 0.008
    vs = np.linspace(0, 5, 50001)
    stops = stopping_distances(vs, a, dt)  # == [stopping_distance(x, a, dt) for x in vs], bit for bit
    for d in (0.001, 0.01, 0.05, 0.2, 1.0):
        v = float(braking_velocity(np.array([d]), np.array([a]), dt)[0])
        exact = vs[stops <= d].max()
        assert exact - a * dt <= v <= exact + 1e-4


def test_beyond_the_limit_the_bound_returns_within_one_period():
    v = braking_velocity(np.array([-0.01]), np.array([4.0]), 0.008)
    assert v[0] == pytest.approx(-0.01 / 0.008)


def test_box_far_from_limits_is_velocity_and_acceleration(ur5_config):
    box = JointVelocityBox(ur5_config.limits, ur5_config.period)
    qd_prev = np.array([0.5, -0.5, 0.99, 0.0, 0.1, -1.19])
    lb, ub = box.compute(ur5_config.q_nominal, qd_prev)
    a_dt = ur5_config.limits.acceleration_max * ur5_config.period
    v = ur5_config.limits.velocity_max
    assert np.allclose(lb, np.maximum(qd_prev - a_dt, -v))
    assert np.allclose(ub, np.minimum(qd_prev + a_dt, v))
    assert not box.conflict.any()


def test_fast_path_agrees_with_the_full_computation(ur5_config):
    rng = np.random.default_rng(3)
    box = JointVelocityBox(ur5_config.limits, ur5_config.period)
    lim = ur5_config.limits
    for _ in range(2000):
        q = rng.uniform(lim.q_min - 0.05, lim.q_max + 0.05)
        qd_prev = rng.uniform(-1.2, 1.2) * lim.velocity_max
        lb, ub = (x.copy() for x in box.compute(q, qd_prev))
        np.subtract(qd_prev, box.a_dt, out=box.lb)
        np.maximum(box.lb, -box.v_max, out=box.lb)
        np.add(qd_prev, box.a_dt, out=box.ub)
        np.minimum(box.ub, box.v_max, out=box.ub)
        full_lb, full_ub = box._compute_near_limits(q, qd_prev)
        assert np.array_equal(lb, full_lb) and np.array_equal(ub, full_ub)


def test_conflict_resolution_priority(ur5_config):
    box = JointVelocityBox(ur5_config.limits, ur5_config.period)
    lim = ur5_config.limits
    a_dt = lim.acceleration_max * ur5_config.period
    q = ur5_config.q_nominal.copy()
    qd_prev = np.zeros(6)
    q[1] = lim.q_max[1] + 0.02  # beyond the upper limit, at rest
    qd_prev[2] = lim.velocity_max[2]  # full speed toward the elbow's upper limit, right at it
    q[2] = lim.q_max[2] - lim.position_margin - 0.001
    qd_prev[3] = 5.0  # beyond the velocity cap by more than a dt
    lb, ub = box.compute(q, qd_prev)
    assert lb[1] == ub[1] == pytest.approx(-a_dt[1])  # hardest allowed move back
    assert lb[2] == ub[2] == pytest.approx(lim.velocity_max[2] - a_dt[2])  # hardest allowed braking
    assert ub[3] <= lim.velocity_max[3]  # velocity cap first
    assert box.conflict[1] and box.conflict[2]
    assert box.explain(q, qd_prev, lb, lb, ub, box.conflict)[1] == "lower:conflict"


# JointVelocityBox.copy_bounds: copies of the last (lb, ub) that later calls do not change.


def test_copy_bounds_equals_the_last_box_and_is_detached():
    cfg = load_robot_config()
    box = JointVelocityBox(cfg.limits, cfg.period)
    lb, ub = box.compute(cfg.q_nominal, np.full(6, 0.05))
    lb_c, ub_c = box.copy_bounds()
    np.testing.assert_array_equal(lb_c, lb)
    np.testing.assert_array_equal(ub_c, ub)
    before = lb_c.copy(), ub_c.copy()
    box.compute(cfg.q_nominal, np.full(6, -0.05))  # overwrites the box's own buffers
    np.testing.assert_array_equal(lb_c, before[0])
    np.testing.assert_array_equal(ub_c, before[1])
    assert not np.array_equal(lb_c, box.lb)


def _near_limits_arrays(box: JointVelocityBox, q: np.ndarray, qd_prev: np.ndarray):
    """The box near the limits in numpy arrays, as it was computed before issue 15's float form:
    the oracle of ``JointVelocityBox._compute_near_limits`` (bits, signed zeros included)."""
    lb = np.maximum(qd_prev - box.a_dt, -box.v_max)
    ub = np.minimum(qd_prev + box.a_dt, box.v_max)
    bad = lb > ub
    if bad.any():
        clipped = np.clip(qd_prev, -box.v_max, box.v_max)
        lb[bad] = clipped[bad]
        ub[bad] = clipped[bad]
    p_lo, p_hi = box.position_box(q)
    too_high = p_hi < lb
    conflict = np.logical_or(too_high, p_lo > ub)
    point = np.where(too_high, lb, ub)
    np.maximum(lb, p_lo, out=lb)
    np.minimum(ub, p_hi, out=ub)
    lb[conflict] = point[conflict]
    ub[conflict] = point[conflict]
    return lb, ub, conflict


def _near_limit_states(lim, rng: np.random.Generator, n: int):
    """States near and beyond the limits: q within the far distance of a limit, on it, past it,
    on the margin; qd_prev up to 1.5x the cap, at the caps, zeros of both signs."""
    for k in range(n):
        q = rng.uniform(lim.q_min - 0.05, lim.q_max + 0.05)
        side = rng.integers(0, 2, 6).astype(bool)
        near = rng.uniform(-0.02, 0.6, 6)
        q = np.where(side, lim.q_max - lim.position_margin - near, lim.q_min + lim.position_margin + near)
        if k % 7 == 0:  # exactly on the margin (a zero distance) for some joints
            on = rng.integers(0, 2, 6).astype(bool)
            q = np.where(on & side, lim.q_max - lim.position_margin, q)
            q = np.where(on & ~side, lim.q_min + lim.position_margin, q)
        qd_prev = rng.uniform(-1.5, 1.5, 6) * lim.velocity_max
        if k % 5 == 0:
            pick = rng.integers(0, 5, 6)
            v = lim.velocity_max
            qd_prev = np.select(
                [pick == 0, pick == 1, pick == 2, pick == 3], [v, -v, np.zeros(6), -np.zeros(6)], qd_prev
            )
        yield q, qd_prev


@pytest.mark.parametrize("period", [0.002, 0.008])
def test_the_box_near_the_limits_has_the_bits_of_the_array_form(ur5_config, period):
    box = JointVelocityBox(ur5_config.limits, period)
    rng = np.random.default_rng(15)
    near = conflicts = 0
    for q, qd_prev in _near_limit_states(ur5_config.limits, rng, 3000):
        lb, ub = (x.copy() for x in box.compute(q, qd_prev))
        ref_lb, ref_ub, ref_conflict = _near_limits_arrays(box, q, qd_prev)
        assert lb.tobytes() == ref_lb.tobytes() and ub.tobytes() == ref_ub.tobytes(), (q, qd_prev)
        assert np.array_equal(box.conflict, ref_conflict) and box.any_conflict == bool(ref_conflict.any())
        near += 1
        conflicts += box.any_conflict
    assert near == 3000 and conflicts > 100  # the conflict branch is exercised too
