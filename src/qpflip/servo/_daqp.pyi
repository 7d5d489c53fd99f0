"""Types of ``qpflip.servo._daqp`` (src/qpflip/servo/_daqp.c): daqp's C functions called directly."""

import numpy as np

WORKSPACE_BYTES: int

class SetupError(ValueError):
    """daqp's setup failed: H not symmetric positive definite, or the bounds inconsistent."""

class Workspace:
    """daqp.Model.setup(H, f, A, bupper, blower, zeros) on daqp's C functions, found in its loaded
    extension ``library`` (``daqp.__file__``, daqp 0.11.0). The arrays are kept (float64,
    C-contiguous); ``x`` and ``lam`` receive each solve's solution and duals."""

    def __init__(
        self,
        library: str,
        H: np.ndarray,
        f: np.ndarray,
        A: np.ndarray,
        bupper: np.ndarray,
        blower: np.ndarray,
        x: np.ndarray,
        lam: np.ndarray,
    ) -> None: ...
    def solve(
        self, H: np.ndarray, f: np.ndarray, A: np.ndarray | None, bupper: np.ndarray, blower: np.ndarray
    ) -> tuple[int, int]:
        """daqp.Model.update(H, f, A, bupper, blower) (not before the first solve), then .solve():
        ``(exitflag, iterations)``; the solution in ``x``. A failed update: its flag, x NaN."""
