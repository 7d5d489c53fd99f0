"""The simulated rig behaves like the real one at its interface."""

from __future__ import annotations

import copy
import dataclasses
import pickle

import numpy as np
import pytest

from qpflip.backends.base import Backend
from qpflip.backends.sim import SimBackend, SimConfig
from qpflip.errors import BackendError, ProtectiveStopError, ShapeError
from qpflip.sim.books import get_book
from qpflip.sim.camera import SyntheticCamera
from qpflip.sim.camera_config import ImagingConfig


@pytest.fixture
def sim(ur5_config, ur5_robot):
    with SimBackend(ur5_config, get_book(1), kinematics=ur5_robot) as backend:
        yield backend


def test_is_a_backend_and_starts_above_the_page(sim, ur5_config):
    assert isinstance(sim, Backend)
    obs = sim.read()
    assert obs.t == 0.0 and np.allclose(obs.q, ur5_config.q_nominal)
    assert obs.tactile is not None and obs.tactile.raw.shape == (16, 3)
    assert obs.image is None  # camera off by default
    pose = sim.pad_pose()
    assert pose.y == pytest.approx(SimConfig().press_y) and pose.theta == pytest.approx(0.0, abs=1e-9)
    assert sim.contact.contact is False


def test_command_integrates_one_period(sim, ur5_config):
    qd = np.array([0.1, -0.1, 0.05, 0.0, 0.02, -0.03])
    sim.command(qd)
    obs = sim.read()
    assert obs.t == pytest.approx(ur5_config.period)
    assert np.allclose(obs.q, ur5_config.q_nominal + qd * ur5_config.period)
    assert np.allclose(obs.qd, qd)


def test_tactile_frames_are_sampled_at_about_100_hz_and_held(sim):
    stamps = set()
    for _ in range(125):  # 1 s at 125 Hz
        sim.command(np.zeros(6))
        stamps.add(sim.read().tactile.t)
    assert 95 <= len(stamps) <= 105


def test_joint_limit_is_a_protective_stop_not_a_clip(ur5_config, ur5_robot):
    sim = SimBackend(ur5_config, get_book(1), kinematics=ur5_robot)
    qd = np.zeros(6)
    qd[3] = 1.0  # wrist 1 upward: its upper limit is 0 rad, 1.57 rad away
    with pytest.raises(ProtectiveStopError, match="joint"):
        for _ in range(1000):
            sim.command(qd)
    q_stop = sim.q.copy()
    assert q_stop[3] <= ur5_config.limits.q_max[3]
    with pytest.raises(ProtectiveStopError):
        sim.read()
    assert isinstance(sim.fault, BackendError)


def test_velocity_lag_is_first_order(ur5_config, ur5_robot):
    sim = SimBackend(ur5_config, get_book(1), SimConfig(velocity_lag=0.05), kinematics=ur5_robot)
    qd = np.full(6, 0.1)
    sim.command(qd)
    expected = 0.1 * (1 - np.exp(-ur5_config.period / 0.05))
    assert np.allclose(sim.read().qd, expected)


def test_bad_commands_are_refused(sim):
    with pytest.raises(ShapeError):
        sim.command(np.zeros(5))
    with pytest.raises(ProtectiveStopError, match="non-finite"):
        sim.command(np.array([np.nan, 0, 0, 0, 0, 0]))


def test_stop_decelerates_within_the_caps(sim, ur5_config):
    qd = np.array([0.3, -0.3, 0.3, 0.0, 0.0, 0.0])
    sim.command(qd)
    sim.stop()
    assert not np.any(sim.read().qd)
    a_dt = ur5_config.limits.acceleration_max * ur5_config.period
    steps = int(np.ceil(np.max(np.abs(qd) / a_dt)))
    assert sim.read().t == pytest.approx(ur5_config.period * (1 + steps))


def test_camera_frames_at_30_fps_when_enabled(ur5_config, ur5_robot):
    config = SimConfig(camera=True, camera_only_lifted=False)
    sim = SimBackend(ur5_config, get_book(1), config, kinematics=ur5_robot)
    stamps = set()
    for _ in range(125):
        sim.command(np.zeros(6))
        obs = sim.read()
        stamps.add(obs.image_t)
        assert obs.image.shape == (480, 640, 3) and obs.image.dtype == np.uint8
    assert 29 <= len(stamps) <= 32
    # by default frames are rendered only while the page is off the block (flat page here)
    lazy = SimBackend(ur5_config, get_book(1), SimConfig(camera=True), kinematics=ur5_robot)
    for _ in range(30):
        lazy.command(np.zeros(6))
        assert lazy.read().image is None


def _frames(sim: SimBackend, cycles: int, look) -> dict[float, np.ndarray]:
    """Run ``cycles`` cycles at rest; the images of the new frames for which ``look(k)`` is true
    (k counts the frames), by their time."""
    seen: dict[float, np.ndarray] = {}
    last, k = None, -1
    for _ in range(cycles):
        sim.command(np.zeros(6))
        obs = sim.read()
        if obs.image_t != last:
            last, k = obs.image_t, k + 1
            if look(k):
                seen[obs.image_t] = obs.image
    return seen


def test_a_frame_is_rendered_when_first_read_with_the_pixels_of_an_eager_render(ur5_config, ur5_robot):
    config = SimConfig(camera=True, camera_only_lifted=False, seed=7)
    sim = SimBackend(ur5_config, get_book(1), config, kinematics=ur5_robot)
    # the frame taken at reset is the generator's first draw: SyntheticCamera.render from a fresh
    # generator with the sim's seed, on the same page and finger, gives the same pixels
    eager = sim.camera.render(sim.contact.curve(), 0.0, np.random.default_rng(7), sim.finger_silhouette())
    obs = sim.read()
    assert obs.image_t == 0.0 and not sim._frame.rendered
    assert np.array_equal(obs.image, eager) and sim._frame.rendered
    assert obs.image is obs.image  # rendered once, then kept
    assert obs == obs and dataclasses.replace(obs, t=1.0).image is obs.image
    for copied in (pickle.loads(pickle.dumps(obs)), copy.deepcopy(obs)):  # the pixels travel along
        assert copied.image_t == 0.0 and np.array_equal(copied.image, eager)


def test_frames_nobody_reads_are_not_rendered_and_change_no_later_frame(ur5_config, ur5_robot, monkeypatch):
    config = SimConfig(camera=True, camera_only_lifted=False, seed=3)
    every = _frames(SimBackend(ur5_config, get_book(1), config, kinematics=ur5_robot), 125, lambda k: True)
    developed = []
    real = SyntheticCamera.develop
    monkeypatch.setattr(
        SyntheticCamera, "develop", lambda self, *a, **k: developed.append(1) or real(self, *a, **k)
    )
    some = _frames(
        SimBackend(ur5_config, get_book(1), config, kinematics=ur5_robot), 125, lambda k: k % 3 == 2
    )
    assert 29 <= len(every) <= 32 and len(some) == len(developed) == len(every) // 3
    for t, image in some.items():  # the frames read after skipped ones: the very pixels
        assert np.array_equal(image, every[t])


def test_develop_needs_the_noise_offsets_when_the_imaging_has_noise():
    cam = SyntheticCamera()
    edge = np.column_stack([np.linspace(0.0, 0.2, 20), np.full(20, 0.03)])
    with pytest.raises(ValueError, match="noise_starts"):
        cam.develop(edge, 0.0, None)
    assert cam.noise_starts(np.random.default_rng(0), ImagingConfig(0.0, 0.0)) is None
    frame = cam.develop(edge, 0.0, None, imaging=ImagingConfig(0.0, 0.0))
    assert np.array_equal(
        frame, cam.render(edge, 0.0, np.random.default_rng(0), imaging=ImagingConfig(0.0, 0.0))
    )
