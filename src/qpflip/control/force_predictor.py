"""Smith predictor of the press force over the link's latency (docs/hardware.md sec. 9).

The press loop ``V_v = PID(P_des - P_s)`` (eq. 5) is tuned on the simulator, where a command acts
on the pad within the next cycle and the pad's frame shows it within the next sample. On the rig
the measured ``P_s`` lags further: the link's extra command cycle, the XELA transport and its
100 Hz re-broadcast. For a stiff book (a few 1e6 counts per m) that extra delay turns the loop's
~60 % correction per cycle into an oscillation (P_s 550-1500 around 1000 on book 5 in the
replay, ``benchmarks/rig_delays.py``).

The controller knows what it commanded. The pad's normal displacement of ``D`` commands
(``D = round(tactile_latency / period)``; those before the last ``base_cycles``, the lag the
simulator's own loop has), ``dz_pending``, is not in the measured ``P_s`` yet; the predictor hands
the stage machine ``P_s + k_hat * dz_pending`` instead (with ``k_hat`` right, the force the
simulator's pad would show, so the press loop keeps the margins it was tuned with), where
``k_hat`` (counts per m) is the local stiffness, estimated on line by a least-squares fit with
forgetting of the measured ``P_s`` increments against the commanded displacement increments
lagged by the same delay (plus the cycle the simulator's own loop has). No model of the book:
``k_hat`` is what the pad reports.

With ``tactile_latency = 0`` the controller builds no predictor (the simulator's runs unchanged).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, replace

from qpflip.control.tactile import TactileFeatures
from qpflip.errors import ConfigError


@dataclass(frozen=True)
class ForcePredictorConfig:
    """Settings of :class:`ForcePredictor`.

    Attributes:
        delay_cycles: Cycles by which P_s lags beyond the simulator's (>= 1).
        window: Cycles over which the increments of the fit are taken (spans >= 3 pad samples).
        forgetting: Per-cycle forgetting factor of the fit (0.97: ~33 cycles of memory).
        min_excitation: Least sum of squared displacement increments [m^2] before ``k_hat``
            is trusted (below it the prediction is 0, the measured force is used).
        k_max: Largest stiffness the fit may report [counts/m].
        base_cycles: The lag the simulator's loop has itself, in cycles (its pad's 100 Hz
            sample-and-hold read at 125 Hz: 0 or 1, 0.5 on average): the predicted force is the
            one the simulator's pad would show, the measured one advanced by the displacement
            between ``base_cycles + delay_cycles`` and ``base_cycles`` commands ago
            (interpolated between cycles).
    """

    delay_cycles: int
    window: int = 5
    forgetting: float = 0.97
    min_excitation: float = (2e-5) ** 2
    k_max: float = 3e7
    base_cycles: float = 0.5

    def __post_init__(self) -> None:
        if self.delay_cycles < 1 or self.window < 1 or self.base_cycles < 0:
            raise ConfigError("delay_cycles and window must be >= 1, base_cycles >= 0")
        if not 0.0 < self.forgetting < 1.0:
            raise ConfigError(f"forgetting must be in (0, 1), got {self.forgetting}")
        if not (self.min_excitation > 0 and self.k_max > 0):
            raise ConfigError("min_excitation and k_max must be > 0")


class ForcePredictor:
    """Predicts P_s over the link's latency from the commanded normal motion (module docstring).

    Per cycle: :meth:`predict` with this cycle's features (before the stage machine), then
    :meth:`record` with the normal velocity [m/s] the command just sent gives the pad (``+z_F``,
    pressing positive). :meth:`reset` whenever the arm is stopped outside the loop.
    """

    def __init__(self, config: ForcePredictorConfig) -> None:
        self.config = config
        n = math.ceil(config.base_cycles) + config.delay_cycles + config.window + 2
        self._z: deque[float] = deque(maxlen=n)  # cumulative commanded normal displacement [m]
        self._p: deque[float] = deque(maxlen=config.window + 1)  # measured P_s per cycle
        self.k_hat = 0.0
        self.reset()

    def reset(self) -> None:
        """Forget the command history and the fit (the stiffness estimate is kept)."""
        self._z.clear()
        self._z.append(0.0)
        self._p.clear()
        self._sxy = self._sxx = 0.0
        self.pending = 0.0  # the last prediction's displacement [m]

    def record(self, v_normal: float, dt: float) -> None:
        """The command just sent moves the pad by ``v_normal * dt`` along +z_F."""
        self._z.append(self._z[-1] + v_normal * dt)

    def _z_ago(self, j: float) -> float:
        """The commanded displacement ``j`` commands ago (linear between cycles; the oldest
        value kept for anything older)."""
        z = self._z
        i = math.floor(j)
        a, frac = len(z) - 1 - i, j - i
        if a <= 0:
            return z[0]
        return z[a] - frac * (z[a] - z[a - 1]) if frac else z[a]

    def predict(self, f: TactileFeatures) -> TactileFeatures:
        """``f`` with P_s (and P_L, P_R by half each: P_dif unchanged) advanced over the delay."""
        cfg = self.config
        if not f.contact:
            self._p.clear()
            self.pending = 0.0
            return f
        z = self._z
        self._p.append(f.p_s)
        d, m, b = cfg.delay_cycles, cfg.window, cfg.base_cycles
        lag = b + d  # P_s now shows the displacement up to ~lag commands ago
        if len(self._p) > m and len(z) > lag + m + 1:
            x = self._z_ago(lag) - self._z_ago(lag + m)
            y = self._p[-1] - self._p[0]
            lam = cfg.forgetting
            self._sxy = lam * self._sxy + x * y
            self._sxx = lam * self._sxx + x * x
            if self._sxx >= cfg.min_excitation:
                self.k_hat = min(max(self._sxy / self._sxx, 0.0), cfg.k_max)
        self.pending = self._z_ago(b) - self._z_ago(lag)
        if self.k_hat == 0.0 or self.pending == 0.0:
            return f
        dp = self.k_hat * self.pending
        if not math.isfinite(dp):
            return f
        return replace(f, p_l=f.p_l + 0.5 * dp, p_r=f.p_r + 0.5 * dp, p_s=f.p_s + dp)
