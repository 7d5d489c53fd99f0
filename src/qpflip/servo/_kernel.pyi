"""Types of the compiled kernel ``qpflip.servo._kernel`` (src/qpflip/servo/_kernel.c)."""

import numpy as np

class StepKernel:
    """The servo step's array work on the buffers of one QPServo (kept for the kernel's life)."""

    def __init__(
        self,
        state: np.ndarray,
        affine: np.ndarray,
        out: np.ndarray,
        clip_lo: np.ndarray,
        clip_hi: np.ndarray,
        stack: np.ndarray,
        rows: int,
        sqrt_w: np.ndarray,
        gram: np.ndarray,
        H: np.ndarray,
        f: np.ndarray,
    ) -> None: ...
    def prepare(
        self, q: np.ndarray, qd_prev: np.ndarray, v_t: float, v_v: float, omega_x: float, check: bool, /
    ) -> int:
        """State, ``out = affine @ state``, the box rows clipped; -1 not finite (with ``check``),
        0 every slack row >= 0, 1 some slack row < 0."""
    def fill(self, J: np.ndarray, /) -> None:
        """The stack's ``W^(1/2) J`` block."""
    def hf(self) -> None:
        """``H = G[:6, :6]``, ``f = G[:6, 6]``."""

def clip(x: np.ndarray, lb: np.ndarray, ub: np.ndarray, out: np.ndarray, /) -> np.ndarray:
    """``x`` clipped to ``[lb, ub]`` into ``out`` (numpy's clip, bit for bit); returns ``out``.
    ``x`` is only read (a solver's x may be a view of its own memory)."""

def activation_holds(
    q: np.ndarray, q_ref: np.ndarray, delta2: float, weights: np.ndarray, lb: np.ndarray, ub: np.ndarray, /
) -> bool:
    """``|q - q_ref|^2 <= delta2`` and ``weights . max(-lb, ub) <= 1``."""

class RowKernel:
    """The Cartesian rows that may bind, on one ConstraintStack's buffers (kept for its life)."""

    def __init__(
        self,
        margin: np.ndarray,
        decel: np.ndarray,
        speed: np.ndarray,
        G: np.ndarray,
        h: np.ndarray,
        room: np.ndarray,
        dt: float,
        safety: float,
        x_offset: np.ndarray,
        eight_a: np.ndarray,
        a_dt: np.ndarray,
        lambda_norm: np.ndarray,
        lambda_rows: np.ndarray,
        fractions: np.ndarray,
        weights: np.ndarray,
        capped: bool,
        headroom: float,
        rate_margin: float,
    ) -> None: ...
    def screen(
        self, c: np.ndarray, g: np.ndarray, lb: np.ndarray, ub: np.ndarray, /
    ) -> tuple[list[int], float]:
        """``ConstraintStack._evaluate`` after the exact values: writes ``room``; returns the rows
        that may bind and -1, or no rows and the new test's ``delta2`` (``weights`` written; -1 if
        there is none)."""
    def brake_setup(
        self,
        a_joint: np.ndarray,
        q_lo: np.ndarray,
        q_hi: np.ndarray,
        reach: np.ndarray,
        lambda_stack: np.ndarray,
        a_needed: np.ndarray,
        decel_floor: np.ndarray,
        decel_max: np.ndarray,
        a_buf: np.ndarray,
        decel_out: np.ndarray,
        share: float,
        /,
    ) -> None:
        """The buffers of ``ConstraintStack._deliverable_deceleration`` (kept; once)."""
    def brake(self, g: np.ndarray, q: np.ndarray, qd: np.ndarray, rows: list[int], /) -> bool:
        """``_deliverable_deceleration`` without the drift: True if the drift is needed (then
        ``brake_drift``), else ``decel_out`` written."""
    def brake_drift(self, drift: np.ndarray, /) -> None:
        """``A -= max(-drift, 0)``, then ``decel_out`` written."""
    def near(
        self, c: np.ndarray, g: np.ndarray, e2: np.ndarray, lb: np.ndarray, ub: np.ndarray, rows: list[int], /
    ) -> tuple[list[int], list[tuple[int, float, float]]]:
        """``ConstraintStack._update_near``'s loop over ``rows``: writes ``room``, and ``G``, ``h`` of
        the rows that can bind; returns their indices and the conflicts ``(j, shortfall, depth)``."""

class StopKernel:
    """The stopping check's arithmetic (``StoppingCheck`` in servo/stopping.py), on its buffers."""

    def __init__(
        self, a_dt: np.ndarray, dt: float, lipschitz: np.ndarray, Lambda: np.ndarray, D: np.ndarray
    ) -> None: ...
    def vertices(self, v: np.ndarray, /) -> int:
        """``StoppingCheck._vertices``: the vertex count, the first rows of ``D`` written (-1: none)."""
    def far(self, q: np.ndarray, q_ref: np.ndarray, v: np.ndarray, c_ref: np.ndarray, /) -> bool:
        """``StoppingCheck.far``."""
    def box(self, c: np.ndarray, g: np.ndarray, v: np.ndarray, E: np.ndarray, /) -> bool:
        """``StoppingCheck._box``."""
    def scan(
        self,
        c: np.ndarray,
        g: np.ndarray,
        v: np.ndarray,
        phase: np.ndarray,
        start: int,
        n: int,
        base: np.ndarray,
        /,
    ) -> int:
        """``StoppingCheck._scan``: the first failing vertex after ``start``, or -1 (``phase`` updated)."""
