"""The cantilever table: built in two halves (one on a helper thread) it equals the one-piece
build, and its rows are converted to floats on first use with the values of ``tolist``."""

from __future__ import annotations

import numpy as np
import pytest

from qpflip.sim.elastica import (
    _cantilever_grid,
    _cantilever_grid_split,
    _PendingRow,
    cantilever_table,
    lazy_rows,
)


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


def test_the_tables_rows_are_converted_on_first_use_with_the_values_of_tolist():
    table = cantilever_table()
    g = np.stack([table.y, table.z, table.theta, table.root_curvature], axis=-1)
    c00, c10, c01, c11 = g[:-1, :-1], g[1:, :-1], g[:-1, 1:], g[1:, 1:]
    cells = np.concatenate([c00, c10 - c00, c01 - c00, c11 - c10 - c01 + c00], axis=-1).tolist()
    nodes = g.tolist()
    for i in (0, 1, len(cells) // 2, len(cells) - 1):  # the eager conversion's values, bit for bit
        assert table._cells[i] == tuple(map(tuple, cells[i]))
        assert table._nodes[i] == tuple(map(tuple, nodes[i]))
        assert all(type(x) is float for x in table._cells[i][3])
    assert table._nodes[len(nodes) - 1] == tuple(map(tuple, nodes[-1]))
    with pytest.raises(IndexError):
        table._cells[len(cells)]
    # a fresh list holds no converted row until one is read; then the row itself
    rows = lazy_rows(g)
    assert all(type(r) is _PendingRow for r in rows)
    assert rows[3][5] == tuple(g[3, 5].tolist()) and type(rows[3]) is tuple
    assert sum(type(r) is tuple for r in rows) == 1
