"""Tactile frames, the p1..p16 map of eq. (1), tare, and the features of eq. (2)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from qpflip.control.tactile import (
    PAPER_TO_SERVER,
    Baseline,
    TactileConfig,
    TactileFeatures,
    TactileProcessor,
    press_image,
    tare,
    to_paper_order,
)
from qpflip.errors import ConfigError, NonFiniteInputError, SensorError, ShapeError
from qpflip.tactile_frame import REST_COUNT, TactileFrame

# Written out by hand from eq. (1): server index k = 4*row + col (row-major from the top-left);
# the paper numbers down the columns. Entry k is the paper's i in p_i for server taxel k.
SERVER_TO_PAPER_P = [1, 5, 9, 13, 2, 6, 10, 14, 3, 7, 11, 15, 4, 8, 12, 16]


def rest_raw() -> np.ndarray:
    return np.full((16, 3), REST_COUNT)


def zero_baseline() -> Baseline:
    return Baseline(offset=rest_raw(), noise=np.zeros((16, 3)), n_samples=1)


def frame_with(k: int, dz: float = 0.0, dy: float = 0.0, t: float = 0.0) -> TactileFrame:
    raw = rest_raw()
    raw[k, 2] += dz
    raw[k, 1] += dy
    return TactileFrame(t, raw)


@pytest.mark.parametrize("k", range(16))
def test_single_pressed_taxel_lands_at_its_paper_index(k: int) -> None:
    z = np.zeros(16)
    z[k] = 500.0
    paper = to_paper_order(z)
    assert np.flatnonzero(paper).tolist() == [SERVER_TO_PAPER_P[k] - 1]


@pytest.mark.parametrize("k", range(16))
def test_single_pressed_taxel_counts_in_its_half(k: int) -> None:
    f = TactileProcessor(zero_baseline()).features(frame_with(k, dz=500.0))
    left = SERVER_TO_PAPER_P[k] <= 8  # p1..p8 are the left two columns
    assert (f.p_l, f.p_r) == ((500.0, 0.0) if left else (0.0, 500.0))
    assert f.p_s == 500.0
    assert f.p_dif == (500.0 if left else -500.0)
    assert f.contact


def test_left_half_is_the_two_left_columns_of_the_pad() -> None:
    cols = [k % 4 for k in range(16)]
    left = [k for k in range(16) if SERVER_TO_PAPER_P[k] <= 8]
    assert sorted(cols[k] for k in left) == [0, 0, 0, 0, 1, 1, 1, 1]


def test_map_is_a_permutation_and_its_own_inverse() -> None:
    assert sorted(PAPER_TO_SERVER.tolist()) == list(range(16))
    assert (PAPER_TO_SERVER[PAPER_TO_SERVER] == np.arange(16)).all()


def test_press_image_is_laid_out_as_eq1() -> None:
    img = press_image(np.arange(16.0))  # server index as the value
    # P_f[r, c] = p_(4c + r + 1); p1 top-left, p4 bottom-left, p13 top-right, p16 bottom-right.
    for r in range(4):
        for c in range(4):
            assert SERVER_TO_PAPER_P[int(img[r, c])] == 4 * c + r + 1


def test_from_flat_orders_x_y_z_per_taxel() -> None:
    flat = np.arange(48.0)
    frame = TactileFrame.from_flat(1.5, flat)
    assert frame.raw[2].tolist() == [6.0, 7.0, 8.0]
    assert frame.t == 1.5
    with pytest.raises(ShapeError, match="48"):
        TactileFrame.from_flat(0.0, np.zeros(47))


def test_tare_averages_rest_samples_and_features_read_no_contact() -> None:
    rng = np.random.default_rng(0)
    offset = REST_COUNT + rng.uniform(-300, 300, size=(16, 3))
    frames = [TactileFrame(i * 0.01, offset + rng.normal(0, 5, (16, 3))) for i in range(50)]
    base = tare(frames)
    assert base.n_samples == 50
    assert np.abs(base.offset - offset).max() < 5.0
    proc = TactileProcessor(base)
    f = proc.features(TactileFrame(1.0, offset + rng.normal(0, 5, (16, 3))))
    assert not f.contact
    assert math.isnan(f.mu)
    assert 0.0 <= f.p_s < TactileConfig().contact_threshold


def test_tare_rejects_too_few_moving_or_loaded_frames() -> None:
    rest = [TactileFrame(0.0, rest_raw()) for _ in range(30)]
    with pytest.raises(SensorError, match="at least 20"):
        tare(rest[:5])
    moving = [TactileFrame(0.0, rest_raw() + (500.0 if i % 2 else 0.0)) for i in range(30)]
    with pytest.raises(SensorError, match="still"):
        tare(moving)
    loaded = [TactileFrame(0.0, rest_raw() * 0.2) for _ in range(30)]
    with pytest.raises(SensorError, match="rest value"):
        tare(loaded)


def test_tare_ignores_dead_taxels() -> None:
    frames = []
    for i in range(30):
        raw = rest_raw()
        raw[3] = 0.0 if i % 2 else 65535.0  # a dead, flickering taxel
        frames.append(TactileFrame(0.0, raw))
    dead = np.zeros(16, bool)
    dead[3] = True
    base = tare(frames, dead=dead)
    assert base.n_samples == 30


def test_dead_taxel_contributes_nothing() -> None:
    dead = np.zeros(16, bool)
    dead[5] = True
    proc = TactileProcessor(zero_baseline(), dead=dead)
    raw = rest_raw()
    raw[5, 2] += 9000.0
    raw[6, 2] += 400.0
    f = proc.features(TactileFrame(0.0, raw))
    assert f.p_s == 400.0


def test_negative_normals_are_clamped_unless_disabled() -> None:
    raw = rest_raw()
    raw[0, 2] += 1000.0
    raw[1, 2] -= 300.0
    frame = TactileFrame(0.0, raw)
    assert TactileProcessor(zero_baseline()).features(frame).p_s == 1000.0
    cfg = TactileConfig(clamp_negative_normal=False)
    assert TactileProcessor(zero_baseline(), cfg).features(frame).p_s == 700.0


def test_tangential_sum_sign_and_mu() -> None:
    raw = rest_raw()
    raw[:, 2] += 100.0  # P_s = 1600
    raw[:, 1] += 20.0  # T_s = +320 along +y_F
    raw[:, 0] -= 50.0  # x shear is not the tangential axis
    frame = TactileFrame(0.0, raw)
    f = TactileProcessor(zero_baseline()).features(frame)
    assert (f.p_s, f.t_s, f.mu) == (1600.0, 320.0, 0.2)
    flipped = TactileProcessor(zero_baseline(), TactileConfig(tangential_sign=-1.0))
    assert flipped.features(frame).t_s == -320.0
    x_axis = TactileProcessor(zero_baseline(), TactileConfig(tangential_axis=0))
    assert x_axis.features(frame).t_s == -800.0


def test_contact_threshold_gates_mu() -> None:
    below = TactileFeatures.from_sums(0.0, 100.0, 99.0, 50.0, contact_threshold=200.0)
    at = TactileFeatures.from_sums(0.0, 100.0, 100.0, 50.0, contact_threshold=200.0)
    assert not below.contact and math.isnan(below.mu)
    assert at.contact and at.mu == 0.25


@pytest.mark.parametrize("bad", [np.zeros((16, 2)), np.zeros((4, 4, 3)), np.zeros(48)])
def test_wrong_shape_is_rejected(bad: np.ndarray) -> None:
    with pytest.raises(ShapeError, match=r"\(16, 3\)"):
        TactileFrame(0.0, bad)


@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf])
def test_non_finite_raw_is_rejected_with_the_taxel(value: float) -> None:
    raw = rest_raw()
    raw[7, 1] = value
    with pytest.raises(NonFiniteInputError, match=r"\[7\]"):
        TactileFrame(0.0, raw)
    with pytest.raises(NonFiniteInputError):
        TactileFrame(math.nan, rest_raw())


def test_non_numeric_raw_and_nan_written_later_are_rejected() -> None:
    with pytest.raises(ShapeError, match="numbers"):
        TactileFrame(0.0, [["a"] * 3] * 16)
    frame = TactileFrame(0.0, rest_raw())
    frame.raw[2, 2] = math.nan  # mutated after validation
    with pytest.raises(NonFiniteInputError, match="drop the frame"):
        TactileProcessor(zero_baseline()).features(frame)


def test_bad_config_and_mask_are_rejected() -> None:
    with pytest.raises(ConfigError):
        TactileConfig(contact_threshold=0.0)
    with pytest.raises(ConfigError):
        TactileConfig(tangential_axis=2)
    with pytest.raises(ConfigError):
        TactileConfig(tangential_sign=0.5)
    with pytest.raises(ShapeError):
        TactileProcessor(zero_baseline(), dead=np.zeros(15, bool))


@settings(max_examples=50, deadline=None)
@given(st.lists(st.floats(0.0, 5000.0), min_size=16, max_size=16))
def test_sums_match_eq2_for_any_pressure_image(normals: list[float]) -> None:
    raw = rest_raw()
    raw[:, 2] += np.array(normals)
    f = TactileProcessor(zero_baseline()).features(TactileFrame(0.0, raw))
    p = to_paper_order(raw[:, 2] - REST_COUNT)  # p1..p16
    assert f.p_l == pytest.approx(p[:8].sum(), abs=1e-6)
    assert f.p_r == pytest.approx(p[8:].sum(), abs=1e-6)
    assert f.p_s == pytest.approx(f.p_l + f.p_r)
    assert f.p_dif == pytest.approx(f.p_l - f.p_r)


def test_features_from_sums_is_the_frozen_record_of_its_values() -> None:
    import dataclasses

    f = TactileFeatures.from_sums(0.5, 300.0, 100.0, 40.0, contact_threshold=200.0)
    assert f == TactileFeatures(0.5, 300.0, 100.0, 400.0, 200.0, 40.0, 0.1, True)
    assert math.isnan(TactileFeatures.from_sums(0.5, 50.0, 20.0, 4.0, contact_threshold=200.0).mu)
    with pytest.raises(dataclasses.FrozenInstanceError):
        f.p_s = 0.0  # type: ignore[misc]
