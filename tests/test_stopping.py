"""The stopping check (servo/stopping.py): its braking path is the joint box's own fallback, an
accepted path never crosses (brute-force oracle: exact kinematics on a fine sampling of the
continuous path), and the plane-stress episodes that crossed before it now give zero."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from qpflip.app.stress import PlaneStressConfig, _plane_candidates, run_plane_stress
from qpflip.servo.constraints import ConstraintStack, make_constraint
from qpflip.servo.limits import JointVelocityBox
from qpflip.servo.qp import QPServo, ServoStatus
from qpflip.servo.robot import FingerRobot
from qpflip.servo.stopping import StoppingCheck
from qpflip.servo.tasks import TaskReferences


@pytest.fixture(scope="module")
def candidates(ur5_config):
    config = _plane_candidates(ur5_config)
    return config, FingerRobot(config)


def _random_planes(rng, config, robot, q, k, start_range=(0.0, 0.3)):
    """``k`` planes on random candidate points, each ``start`` from the point at ``q``."""
    planes = []
    for j in range(k):
        c = config.constraints[int(rng.integers(len(config.constraints)))]
        n = rng.normal(size=3)
        n /= np.linalg.norm(n)
        p = robot.frame_positions(q, [robot.constraint_frames[c.name]])[0]
        start = rng.uniform(*start_range)
        name = f"{c.name}#{j}"
        robot.constraint_frames[name] = robot.constraint_frames[c.name]
        planes.append(
            replace(c, name=name, normal=tuple(n.tolist()), offset=float(n @ p - start), margin=0.0)
        )
    return planes


@pytest.mark.parametrize("period", [0.008, 0.002])
def test_the_path_is_the_joint_boxs_hardest_deceleration(ur5_config, period):
    """``displacements`` are where the box's fallback ``clip(0, lb, ub)``, applied after one
    period at the command, takes each joint, period by period, until rest (to rounding)."""
    rng = np.random.default_rng(0)
    config = ur5_config.with_period(period)
    lim = config.limits
    box = JointVelocityBox(lim, period)
    stack = ConstraintStack([], lim, period)
    check = StoppingCheck(stack, lim, period)
    q0 = np.asarray(config.q_nominal, dtype=float)
    for _ in range(50):
        v = rng.uniform(-1, 1, 6) * lim.velocity_max * (rng.random(6) < 0.8)
        D = check.displacements(v)
        assert np.allclose(D[-1], check.total(v), rtol=0, atol=1e-12)
        q, qd, path = q0 + v * period, v, [np.abs(v * period)]
        while np.any(qd != 0.0):
            lb, ub = box.compute(q, qd)
            qd = np.clip(0.0, lb, ub)
            q = q + qd * period
            path.append(np.abs(q - q0))
        assert len(path) == len(D) + 1 or np.allclose(path[-1], path[-2])  # the last step may be ~0
        walked = np.array(path[: len(D)])
        assert np.allclose(walked, D, rtol=0, atol=1e-9)
        assert np.all(walked <= D + 1e-12)  # the check's path covers the real one


def test_an_accepted_path_never_crosses(candidates):
    """Brute-force oracle: random states, three random planes (some with their point up to 1 cm
    past them), random commands; every command the check accepts is followed to rest with exact
    kinematics at 8 points per period (its path brakes each joint at its cap): no point goes from
    the allowed side of its plane to past it (neither one that started clear nor one that started
    past its plane and came back), and none past its plane goes deeper."""
    base, robot = candidates
    rng = np.random.default_rng(1)
    lim = base.limits
    accepted = rejected = crossings = deeper = came_back = 0
    for trial in range(120):
        period = (0.008, 0.002)[trial % 2]
        q = rng.uniform(lim.q_min + 0.3, lim.q_max - 0.3)
        planes = _random_planes(rng, base, robot, q, 3, (-0.01, 0.15))
        stack = ConstraintStack([make_constraint(c, robot) for c in planes], lim, period)
        check = StoppingCheck(stack, lim, period)
        v = rng.uniform(-1, 1, 6) * lim.velocity_max * rng.uniform(0.05, 1.0)
        _, J = robot.kinematics(q)
        c, g = (x.copy() for x in stack.exact_values(robot, J))
        if not check.holds(robot, q, v, c, g):
            rejected += 1
            continue
        accepted += 1
        a_dt = np.asarray(lim.acceleration_max) * period
        x, qd, before = q.copy(), v.copy(), c
        while np.any(qd != 0.0):
            for s in np.linspace(0.0, 1.0, 9)[1:]:
                value = stack.values(robot, x + qd * period * s)
                crossings += int(np.sum((before >= 0.0) & (value < -1e-12)))
                deeper += int(np.sum((before < 0.0) & (value < before - 1e-12)))
                before = value
            x = x + qd * period
            qd = np.sign(qd) * np.maximum(np.abs(qd) - a_dt, 0.0)
        came_back += bool(np.any((c < 0.0) & (before >= 0.0)))
    assert crossings == 0 and deeper == 0
    assert accepted > 30 and rejected > 5, (accepted, rejected)  # both branches exercised
    assert came_back > 0  # some kept paths bring a point back across its plane (and keep it)


def test_far_from_every_plane_no_kinematics_is_needed(candidates):
    base, robot = candidates
    rng = np.random.default_rng(2)
    lim = base.limits
    q = np.asarray(base.q_nominal, dtype=float)
    planes = _random_planes(rng, base, robot, q, 3, (2.0, 3.0))
    stack = ConstraintStack([make_constraint(c, robot) for c in planes], lim, base.period)
    robot.kinematics(q)
    stack.update(robot, np.zeros((6, 6)), q, -np.asarray(lim.velocity_max), np.asarray(lim.velocity_max))
    check = StoppingCheck(stack, lim, base.period)
    assert check.far(q, np.asarray(lim.velocity_max))
    near = _random_planes(rng, base, robot, q, 1, (0.0, 0.001))
    stack = ConstraintStack([make_constraint(c, robot) for c in near], lim, base.period)
    stack.update(robot, np.zeros((6, 6)), q, -np.asarray(lim.velocity_max), np.asarray(lim.velocity_max))
    assert not StoppingCheck(stack, lim, base.period).far(q, np.asarray(lim.velocity_max))


def test_a_rejected_command_becomes_the_previous_commands_next_braking_step(candidates):
    """Full speed toward a plane 2 cm away: the QP's command is rejected, and the servo brakes
    every joint at its cap from the previous command (status ``stopping``, the rows named)."""
    base, robot = candidates
    lim = base.limits
    q = np.asarray(base.q_nominal, dtype=float)
    qd_prev = np.asarray(lim.velocity_max) * np.array([1, -1, 1, -1, 1, -1])
    p = robot.frame_positions(q, [robot.constraint_frames["rand@finger"]])[0]
    pose, J = robot.kinematics(q)
    # A plane ahead of the finger's current motion, 2 cm away.
    velocity = pose.rotation @ (J[:3] @ qd_prev)
    n = -velocity / np.linalg.norm(velocity)
    plane = replace(base.constraints[0], name="ahead", normal=tuple(n.tolist()), offset=float(n @ p - 0.02))
    robot.constraint_frames["ahead"] = robot.constraint_frames["rand@finger"]
    servo = QPServo(base.with_constraints((plane,)), robot=robot)
    qd, diag = servo.step(q, qd_prev, TaskReferences(0.0, 0.0, 0.0))
    assert diag.status == ServoStatus.STOPPING
    a_dt = np.asarray(lim.acceleration_max) * base.period
    assert np.allclose(qd, np.sign(qd_prev) * np.maximum(np.abs(qd_prev) - a_dt, 0.0), rtol=0, atol=1e-12)
    assert "ahead:stopping" in diag.binding


@pytest.mark.parametrize(
    "seed, episode",
    [(3, 59), (8, 153), (10, 61), (12, 185)],
)
def test_plane_stress_episodes_that_crossed_before_the_stopping_check(ur5_config, seed, episode):
    """Episodes that crossed at cde3efb (1 crossing + 8 deeper steps in seed 3's episode 59,
    1 + 2 in seed 8's 153, 1 + 18 in seed 10's 61), replayed alone (docs/benchmarks.md); and seed
    12's 185, a pad corner starting 0.13 mm past its plane, which the first stopping check (a24f525:
    points past their plane not checked) let cross back and forth 35 times."""
    report = run_plane_stress(
        ur5_config, PlaneStressConfig(episodes=episode + 1, steps=400, seed=seed, first_episode=episode)
    )
    assert report.episodes == 1 and report.cycles == 400
    assert report.violations == dict.fromkeys(report.violations, 0)
    assert report.stopping_cycles > 0


def test_a_tilt_cone_is_checked_the_same_way(ur5_config):
    """The brute-force oracle for a tilt cone (the finger axis within theta of straight down,
    ``Lambda = 1``): kept commands never take the axis out of the cone, nor further out."""
    base_cone = replace(
        ur5_config.constraints[0],
        name="cone",
        kind="tilt_cone",
        frame="finger",
        normal=(0.0, 0.0, -1.0),
        offset=0.5,
        margin=0.0,
        point=(0.0, 0.0, 0.0),
    )
    rng = np.random.default_rng(5)
    lim = ur5_config.limits
    robot = FingerRobot(ur5_config)
    q0 = np.asarray(ur5_config.q_nominal, dtype=float)
    kept = rejected = violations = 0
    for trial in range(60):
        period = (0.008, 0.002)[trial % 2]
        cone = replace(base_cone, offset=float(rng.uniform(0.2, 0.6)))
        stack = ConstraintStack([make_constraint(cone, robot)], lim, period)
        check = StoppingCheck(stack, lim, period, compiled=bool(trial % 3))
        q = q0 + rng.uniform(-0.5, 0.5, 6)
        v = rng.uniform(-1, 1, 6) * lim.velocity_max * rng.uniform(0.05, 1.0)
        _, J = robot.kinematics(q)
        c, g = (x.copy() for x in stack.exact_values(robot, J))
        if not check.holds(robot, q, v, c, g):
            rejected += 1
            continue
        kept += 1
        a_dt = np.asarray(lim.acceleration_max) * period
        x, qd, before = q.copy(), v.copy(), c
        while np.any(qd != 0.0):
            for s in np.linspace(0.0, 1.0, 9)[1:]:
                value = stack.values(robot, x + qd * period * s)
                violations += int(np.sum((before >= 0.0) & (value < -1e-12)))
                violations += int(np.sum((before < 0.0) & (value < before - 1e-12)))
                before = value
            x = x + qd * period
            qd = np.sign(qd) * np.maximum(np.abs(qd) - a_dt, 0.0)
    assert violations == 0
    assert kept > 10 and rejected > 5, (kept, rejected)
