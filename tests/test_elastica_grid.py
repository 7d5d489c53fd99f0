"""The cantilever table built in two halves (one on a helper thread) equals the one-piece build."""

from __future__ import annotations

import numpy as np
import pytest

from qpflip.sim.elastica import _cantilever_grid, _cantilever_grid_split


@pytest.mark.parametrize("n_alpha", [1, 2, 7, 24])
def test_split_build_is_the_whole_grid_bit_for_bit(n_alpha):
    alpha = np.linspace(0.0, 80.0, n_alpha)
    phi = np.linspace(0.0, np.pi, 19)
    whole = _cantilever_grid(alpha, phi, steps=32)
    # the split build uses the default 128 steps: compare it with the whole grid at 128 too
    for a, b in zip(_cantilever_grid(alpha, phi), _cantilever_grid_split(alpha, phi)):
        assert a.shape == b.shape == (n_alpha, 19)
        assert np.array_equal(a, b)
        assert not b.flags.writeable
    # any cut gives the same rows (each node is integrated on its own)
    for cut in range(1, n_alpha):
        parts = [_cantilever_grid(alpha[:cut], phi, steps=32), _cantilever_grid(alpha[cut:], phi, steps=32)]
        for k, arr in enumerate(whole):
            assert np.array_equal(np.concatenate([parts[0][k], parts[1][k]]), arr)
