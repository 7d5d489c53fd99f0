"""The rig's delays replayed in the simulator (qpflip.testing.sim_delays): each one does what the
rig does, in simulated time."""

from __future__ import annotations

import numpy as np
import pytest

from qpflip.backends.base import Backend
from qpflip.backends.sim import SimBackend, SimConfig
from qpflip.errors import ConfigError
from qpflip.sim.books import get_book
from qpflip.testing.sim_delays import DelayConfig, DelayedBackend, step_test_cycles


@pytest.fixture
def make(ur5_config, ur5_robot):
    def build(config: DelayConfig, sim_config: SimConfig = SimConfig()) -> DelayedBackend:
        return DelayedBackend(SimBackend(ur5_config, get_book(1), sim_config, kinematics=ur5_robot), config)

    return build


def test_no_delay_is_the_plain_simulator(make, ur5_config, ur5_robot):
    delayed = make(DelayConfig())
    plain = SimBackend(ur5_config, get_book(1), kinematics=ur5_robot)
    assert isinstance(delayed, Backend)
    rng = np.random.default_rng(3)
    for _ in range(30):
        a, b = delayed.read(), plain.read()
        assert a.t == b.t and np.array_equal(a.q, b.q) and np.array_equal(a.tactile.raw, b.tactile.raw)
        qd = rng.normal(0.0, 0.01, 6)
        delayed.command(qd)
        plain.command(qd)


@pytest.mark.parametrize("k", [1, 2, 3])
def test_a_command_sent_at_cycle_n_shows_in_the_read_of_cycle_n_plus_k(make, k):
    assert step_test_cycles(make(DelayConfig(command_cycles=k))) == k


def test_joints_integrate_the_command_of_k_minus_1_cycles_before(make, ur5_config):
    backend = make(DelayConfig(command_cycles=3))
    dt = ur5_config.period
    sent = [np.full(6, 0.001 * (i + 1)) for i in range(8)]
    q = [backend.read().q]
    for cmd in sent:
        backend.command(cmd)
        q.append(backend.read().q)
    moved = np.diff(np.asarray(q), axis=0) / dt  # velocity integrated over each cycle
    assert np.allclose(moved[:2], 0.0)
    assert np.allclose(moved[2:], np.asarray(sent[:-2]))


def test_speedj_tracks_at_the_leading_axis_acceleration(make, ur5_config):
    a = 2.0
    backend = make(DelayConfig(acceleration=a))
    step = a * ur5_config.period
    target = np.array([0.1, 0.05, 0.0, 0.0, 0.0, -0.02])
    qd = []
    for _ in range(15):
        backend.read()
        backend.command(target)
        qd.append(backend.inner.qd.copy())
    qd_a = np.asarray(qd)
    assert qd_a[0, 0] == pytest.approx(step)  # the leading axis at the limit ...
    assert qd_a[0, 1] == pytest.approx(step / 2)  # ... the others scaled with it
    assert np.allclose(qd_a[-1], target)  # 0.1 / (2 * 0.008) = 6.25 cycles to get there


def test_late_commands_hold_the_previous_target_and_never_override_a_newer_one(make):
    backend = make(DelayConfig(late_fraction=0.5, seed=1))
    applied = []
    for i in range(60):
        backend.read()
        backend.command(np.full(6, 1e-3 * i))
        applied.append(backend.inner.qd[0])
    assert applied == sorted(applied)  # never back to an older command
    held = sum(1 for i, v in enumerate(applied) if v < 1e-3 * i - 1e-12)
    assert 15 <= held <= 45  # about half the cycles run on the previous command


def test_tactile_samples_are_held_between_100_hz_broadcasts_and_arrive_late(make, ur5_config):
    transport = 0.010
    backend = make(DelayConfig(tactile_rate=100.0, tactile_phase=0.003, tactile_transport=transport))
    plain_t, seen = [], []
    for _ in range(250):
        obs = backend.read()
        plain_t.append(obs.t)
        seen.append(None if obs.tactile is None else obs.tactile.t)
        backend.command(np.zeros(6))
    stamps = [s for s in seen if s is not None]
    assert seen[0] is None  # nothing has arrived at t = 0
    # arrivals at 0.003 + j / 100 + transport, one per broadcast: ~100 Hz, held in between
    arrivals = sorted(set(stamps))
    assert np.allclose(np.diff(arrivals), 0.01)
    assert arrivals[0] == pytest.approx(0.003 + transport)
    assert all(s <= t + 1e-12 for s, t in zip(seen, plain_t) if s is not None)
    held = sum(1 for a, b in zip(stamps, stamps[1:]) if a == b)
    assert 40 <= held <= 60  # 125 Hz reads of 100 Hz frames: every 5th read sees no new one


def test_camera_frames_arrive_after_the_latency_stamped_as_configured(make):
    sim_config = SimConfig(camera=True, camera_only_lifted=False)
    latency = 0.040
    for stamp in ("arrival", "capture"):
        backend = make(DelayConfig(camera_latency=latency, camera_stamp=stamp), sim_config)
        captures, delivered = [], []
        for _ in range(25):
            inner = backend.inner.read()
            obs = backend.read()
            captures.append(inner.image_t)
            delivered.append((obs.t, obs.image_t))
            backend.command(np.zeros(6))
        first_capture = captures[0]
        t_seen = next(t for t, s in delivered if s is not None)
        assert t_seen >= first_capture + latency - 1e-12
        stamp_seen = next(s for _, s in delivered if s is not None)
        expected = first_capture + latency if stamp == "arrival" else first_capture
        assert stamp_seen == pytest.approx(expected)


def test_bad_delay_configs_are_rejected():
    with pytest.raises(ConfigError):
        DelayConfig(command_cycles=0)
    with pytest.raises(ConfigError):
        DelayConfig(late_fraction=1.0)
    with pytest.raises(ConfigError):
        DelayConfig(camera_stamp="never")  # type: ignore[arg-type]
