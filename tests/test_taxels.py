"""Synthetic XELA frames from the page model's contact: layout, signs, gain, noise, hold."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from qpflip.control.tactile import Baseline, TactileConfig, TactileProcessor
from qpflip.errors import ConfigError, NonFiniteInputError
from qpflip.sim import winkler
from qpflip.sim.pad import PadGeometry
from qpflip.sim.taxels import COUNTS_PER_NEWTON, NOISE_BLOCK, TaxelConfig, TaxelModel
from qpflip.tactile_frame import TactileFrame

PAD = PadGeometry()


class Contact:
    """The four fields of a ContactState the taxel model reads (plus ``contact``)."""

    def __init__(self, n: float = 0.0, t: float = 0.0, tilt: float = 0.0, pen: float | None = None) -> None:
        self.normal_force, self.tangential_force, self.relative_tilt = n, t, tilt
        self.contact = n > 0.0
        s = math.sin(tilt)
        self.penetration = pen if pen is not None else winkler.compression(n, s, PAD.side, PAD.kb)


def quiet(**kw) -> TaxelModel:
    return TaxelModel(PAD, TaxelConfig(noise_sigma=0.0, offset_sigma=0.0, **kw), np.random.default_rng(0))


def features(model: TaxelModel, contact: Contact):
    """The project's own eq. (2) features of one fresh frame (tare = the model's offsets)."""
    proc = TactileProcessor(
        Baseline(model.offsets, np.zeros((16, 3)), 1),
        TactileConfig(contact_threshold=1.0, clamp_negative_normal=False),
    )
    return proc.features(TactileFrame(0.0, model.sample(contact)))


def test_rest_frame_is_the_offsets_near_32768() -> None:
    m = TaxelModel(PAD, rng=np.random.default_rng(3))
    raw = m.sample(Contact())
    assert raw.shape == (16, 3)
    assert np.all(np.abs(raw - 32768) < 400)
    assert np.array_equal(raw, np.rint(raw))  # integer counts


def test_sum_of_z_counts_is_the_gain_times_the_normal_force() -> None:
    f = features(quiet(), Contact(n=0.3))
    assert f.p_s == pytest.approx(COUNTS_PER_NEWTON * 0.3, abs=16)
    assert f.t_s == pytest.approx(0.0, abs=1e-9)


def test_tangential_counts_follow_the_force_along_plus_y_f() -> None:
    for t in (0.1, -0.05):
        f = features(quiet(), Contact(n=0.3, t=t))
        assert f.t_s == pytest.approx(COUNTS_PER_NEWTON * t, abs=16)
        assert f.mu == pytest.approx(t / 0.3, abs=5e-3)  # per-taxel rounding


@pytest.mark.parametrize("tilt", [0.01, 0.05, 0.3])
def test_positive_relative_tilt_unloads_the_left_columns(tilt: float) -> None:
    # Left columns (p1..p8, server cols 0-1) lie at -y_F; a positive tilt lifts them (pad.py).
    pos = features(quiet(), Contact(n=0.3, tilt=tilt))
    neg = features(quiet(), Contact(n=0.3, tilt=-tilt))
    assert pos.p_dif < 0.0 < neg.p_dif
    assert pos.p_dif == pytest.approx(-neg.p_dif, rel=1e-6)
    assert pos.p_s == pytest.approx(COUNTS_PER_NEWTON * 0.3, abs=16)


def test_aligned_pad_has_no_pressure_difference() -> None:
    assert features(quiet(), Contact(n=0.5)).p_dif == pytest.approx(0.0, abs=2.0)


def test_small_tilt_p_dif_is_the_winkler_moment() -> None:
    # Full contact: F_L - F_R = -kb a^2 s / 4 with s = sin(tilt) (two columns per half).
    n, tilt = 0.4, 0.004
    f = features(quiet(), Contact(n=n, tilt=tilt))
    expect = -COUNTS_PER_NEWTON * PAD.kb * PAD.side**2 * math.sin(tilt) / 4.0
    assert f.p_dif == pytest.approx(expect, rel=0.02)


def test_large_tilt_loads_one_side_only() -> None:
    m = quiet()
    shares = m.column_shares(-5e-4, 0.2)  # lightly pressed, strongly tilted: only eta > 2.5 mm
    assert sum(shares) == pytest.approx(1.0)
    assert shares[0] == shares[1] == 0.0 and shares[3] > shares[2] > 0.0


def test_rows_are_alike_and_the_layout_is_row_major() -> None:
    f = quiet().forces(0.4, 0.1, 1e-4, 0.02)
    grid = f[:, 2].reshape(4, 4)  # [row, col]
    assert np.allclose(grid, grid[0])  # uniform along x_F
    assert np.all(np.diff(grid[0]) > 0.0)  # right columns (+y_F) carry more at positive tilt
    assert np.allclose(f[:, 0], 0.0)


def test_same_seed_same_frames_and_noise_statistics() -> None:
    a = TaxelModel(PAD, rng=np.random.default_rng(7))
    b = TaxelModel(PAD, rng=np.random.default_rng(7))
    c = TaxelModel(PAD, rng=np.random.default_rng(8))
    ra, rb, rc = a.sample(Contact()), b.sample(Contact()), c.sample(Contact())
    assert np.array_equal(ra, rb) and not np.array_equal(ra, rc)
    frames = np.stack([a.sample(Contact()) for _ in range(400)])
    assert frames.std(axis=0).mean() == pytest.approx(a.config.noise_sigma, rel=0.15)


def test_frames_are_held_between_samples_at_the_sensor_rate() -> None:
    m = TaxelModel(PAD, rng=np.random.default_rng(0))
    first = m.read(0.0, Contact(n=0.2))
    assert m.sample_time == 0.0
    held = m.read(0.008, Contact(n=0.4))  # 125 Hz cycle inside the 10 ms sample period
    assert np.array_equal(first, held)
    fresh = m.read(0.016, Contact(n=0.4))
    assert m.sample_time == 0.016
    assert fresh[:, 2].sum() > first[:, 2].sum() + 0.15 * COUNTS_PER_NEWTON
    assert m.frame(0.017, Contact(n=0.4)).t == pytest.approx(0.016)


def test_a_held_frame_is_one_immutable_frame_per_sample() -> None:
    m = TaxelModel(PAD, rng=np.random.default_rng(0))
    first = m.frame(0.0, Contact(n=0.2))
    held = m.frame(0.008, Contact(n=0.4))  # the same sample: the same frame object
    assert held is first
    with pytest.raises(ValueError):
        held.raw[0, 2] = 0.0  # read-only: no consumer can change what the next cycle sees
    fresh = m.frame(0.016, Contact(n=0.4))
    assert fresh is not first and fresh.t == 0.016
    assert np.array_equal(fresh.raw, m.read(0.017, Contact(n=0.4)))  # read() shows the held sample
    copy = m.read(0.018, Contact(n=0.4))
    copy[0, 2] = 0.0  # read() hands out a writable copy: the held frame is unchanged
    assert fresh.raw[0, 2] != 0.0 and m.frame(0.019, Contact(n=0.4)) is fresh


def test_counts_are_clipped_to_16_bits() -> None:
    raw = quiet().sample(Contact(n=1e3))
    assert raw.max() == 65535.0


def test_bad_inputs_raise() -> None:
    with pytest.raises(ConfigError):
        TaxelConfig(counts_per_newton=0.0)
    with pytest.raises(ConfigError):
        TaxelModel(PadGeometry(n=3))
    with pytest.raises(NonFiniteInputError):
        quiet().sample(Contact(n=math.nan))


# The taxel model's noise drawn ahead in blocks is the per-sample stream (same seeded values).


def test_block_noise_equals_per_sample_draws_across_blocks_and_reset():
    cfg = TaxelConfig()
    model = TaxelModel(PadGeometry(), cfg, np.random.default_rng(11))
    ref = np.random.default_rng(11)
    offsets = cfg.rest + ref.normal(0.0, cfg.offset_sigma, (16, 3))
    free = SimpleNamespace(
        contact=False, normal_force=0.0, tangential_force=0.0, penetration=0.0, relative_tilt=0.0
    )
    for k in range(NOISE_BLOCK + 40):  # crosses a block boundary
        if k == 100:
            model.reset()  # the stream goes on: reset forgets the held frame, not the noise
        expected = np.clip(np.rint(offsets + ref.normal(0.0, cfg.noise_sigma, (16, 3))), 0, 65535)
        np.testing.assert_array_equal(model.sample(free), expected)


def test_sample_is_offsets_plus_gain_forces_plus_noise_clipped_including_saturation():
    cfg = TaxelConfig()
    model = TaxelModel(PadGeometry(), cfg, np.random.default_rng(5))
    ref = np.random.default_rng(5)
    offsets = cfg.rest + ref.normal(0.0, cfg.offset_sigma, (16, 3))
    rng = np.random.default_rng(2)
    for k in range(600):
        n = [0.0, 0.4, 40.0, 80.0][k % 4] * rng.uniform(0.5, 1.0)  # 40-80 N saturates 16 bits
        contact = SimpleNamespace(
            contact=n > 0.0,
            normal_force=n,
            tangential_force=rng.uniform(-1.0, 1.0) * n,
            penetration=rng.uniform(0.0, 5e-4),
            relative_tilt=rng.uniform(-0.3, 0.3),
        )
        forces = model.forces(n, contact.tangential_force, contact.penetration, contact.relative_tilt)
        raw = offsets + cfg.counts_per_newton * forces
        expected = np.clip(np.rint(raw + ref.normal(0.0, cfg.noise_sigma, (16, 3))), 0, 65535)
        np.testing.assert_array_equal(model.sample(contact), expected)
