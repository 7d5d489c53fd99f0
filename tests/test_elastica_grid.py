"""The cantilever table built in two halves (one on a helper thread) equals the one-piece build."""

from __future__ import annotations

import numpy as np
import pytest

from qpflip.sim.elastica import _cantilever_grid, _cantilever_grid_split, _float_tuples, cantilever_table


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


def test_the_tables_float_tuples_hold_the_bits_of_tolist():
    g = np.random.default_rng(0).normal(size=(6, 5, 16)) * 10.0 ** np.arange(-8, 8)
    g[0, 0, 0], g[1, 2, 3], g[2, 1, 0] = -0.0, np.nan, np.inf
    nested = _float_tuples(g)
    expected = g.tolist()
    assert len(nested) == 6 and all(len(row) == 5 for row in nested)
    for i in range(6):
        for j in range(5):
            assert type(nested[i][j]) is tuple and len(nested[i][j]) == 16
            assert np.array(nested[i][j]).tobytes() == np.array(expected[i][j]).tobytes()
    table = cantilever_table()  # the cells are the corner node and its differences, as tuples
    assert (
        table._cells[3][4][:4]
        == table._nodes[3][4]
        == tuple(
            np.array([table.y[3, 4], table.z[3, 4], table.theta[3, 4], table.root_curvature[3, 4]]).tolist()
        )
    )
