"""The press force's Smith predictor (control/force_predictor.py) on scripted signals."""

from __future__ import annotations

import pytest

from qpflip.control.force_predictor import ForcePredictor, ForcePredictorConfig
from qpflip.control.tactile import TactileFeatures
from qpflip.errors import ConfigError

DT = 0.008


def features(p_s: float, p_dif: float = 0.0) -> TactileFeatures:
    return TactileFeatures.from_sums(0.0, 0.5 * (p_s + p_dif), 0.5 * (p_s - p_dif), 0.0, 200.0)


def press_loop(k: float, delay: int, predictor: ForcePredictor | None, cycles: int = 400) -> list[float]:
    """A P press loop (the stage machine's kp) on a pad of stiffness k [counts/m] whose force shows
    ``delay`` cycles late beyond the simulator's one (its pad's sample-and-hold); returns the
    measured P_s per cycle."""
    kp, p_des = 1.6e-5, 1000.0
    z = [2e-4] * (delay + 3)  # pad depth [m] per cycle, in contact from the start
    measured = []
    for _ in range(cycles):
        p_meas = k * z[-2 - delay]
        f = features(p_meas)
        if predictor is not None:
            f = predictor.predict(f)
        v = max(min(kp * (p_des - f.p_s), 0.005), -0.005)
        z.append(z[-1] + v * DT)
        if predictor is not None:
            predictor.record(v, DT)
        measured.append(p_meas)
    return measured


def test_the_delayed_stiff_press_loop_oscillates_and_the_predictor_settles_it():
    k, delay = 6e6, 3  # book 5's order of stiffness; 3 cycles = 1 command cycle + ~15 ms of XELA
    plain = press_loop(k, delay, None)
    fixed_predictor = ForcePredictor(ForcePredictorConfig(delay))
    fixed = press_loop(k, delay, fixed_predictor)
    tail_plain, tail_fixed = plain[-100:], fixed[-100:]
    assert max(tail_plain) - min(tail_plain) > 500  # a limit cycle (P_s clamps at the speed cap)
    assert max(abs(p - 1000.0) for p in tail_fixed) < 10
    assert fixed_predictor.k_hat == pytest.approx(k, rel=0.2)


def test_without_extra_delay_the_loop_is_stable_as_tuned():
    tail = press_loop(6e6, 0, None)[-100:]
    assert max(abs(p - 1000.0) for p in tail) < 1


def test_stiffness_is_learnt_from_a_ramp_and_the_prediction_adds_the_pending_motion():
    k, d = 2e6, 2
    pred = ForcePredictor(ForcePredictorConfig(d))
    z = [0.0] * (d + 3)
    v = 1e-3
    for _ in range(60):
        pred.predict(features(300.0 + k * z[-2 - d]))  # in contact throughout
        z.append(z[-1] + v * DT)
        pred.record(v, DT)
    assert pred.k_hat == pytest.approx(k, rel=0.05)
    f = features(1500.0, p_dif=40.0)
    out = pred.predict(f)
    assert out.p_s == pytest.approx(1500.0 + pred.k_hat * d * v * DT)
    assert out.p_dif == pytest.approx(40.0)  # the tilt loop's input is untouched
    assert out.mu == f.mu and out.contact


def test_no_contact_no_excitation_no_prediction():
    pred = ForcePredictor(ForcePredictorConfig(3))
    for _ in range(20):  # approaching: moving, P_s below the contact threshold
        f = features(50.0)
        assert pred.predict(f) is f
        pred.record(2e-3, DT)
    held = features(1000.0)
    for _ in range(20):  # in contact, at rest: no displacement, nothing to learn or add
        assert pred.predict(held).p_s == 1000.0
        pred.record(0.0, DT)
    assert pred.k_hat == 0.0


def test_bad_configs_are_rejected():
    with pytest.raises(ConfigError):
        ForcePredictorConfig(0)
    with pytest.raises(ConfigError):
        ForcePredictorConfig(2, forgetting=1.0)


def test_the_controller_predicts_only_when_a_tactile_latency_is_declared():
    from qpflip.control.controller import ControllerConfig, _force_predictor

    assert _force_predictor(ControllerConfig().tactile_latency, 0.008) is None  # the simulator's runs
    assert _force_predictor(0.003, 0.008) is None  # under half a cycle
    rig = _force_predictor(0.023, 0.008)  # the stand-in at 125 Hz: 8 ms link + 10 ms XELA + 5 ms
    assert rig is not None and rig.config.delay_cycles == 3
    assert _force_predictor(0.017, 0.002).config.delay_cycles == 8  # type: ignore[union-attr]
    with pytest.raises(ConfigError):
        ControllerConfig(tactile_latency=-0.01)
