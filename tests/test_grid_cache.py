"""The disk cache of the elastica grid: the values read back are the computed ones bit for bit,
stale or broken files are never used, and an unusable folder only costs the computation."""

from __future__ import annotations

import numpy as np
import pytest

from qpflip.sim import grid_cache
from qpflip.sim.elastica import _cantilever_grid_split
from qpflip.sim.grid_cache import cache_dir, cached_grid

CALLS: list[tuple[int, int]] = []


def squares(a: np.ndarray, b: np.ndarray, power: int = 2) -> tuple[np.ndarray, np.ndarray]:
    CALLS.append((a.size, b.size))
    return np.sqrt(a) ** power, np.outer(a, b)


@pytest.fixture(autouse=True)
def fresh_calls():
    CALLS.clear()


def test_a_second_call_reads_the_file_bit_for_bit_without_computing(tmp_path):
    a, b = np.linspace(0.1, 7.0, 13), np.linspace(-1.0, 1.0, 5)
    first = cached_grid("sq", squares, a, b, folder=tmp_path)
    assert len(CALLS) == 1 and len(list(tmp_path.glob("sq-*.npz"))) == 1
    second = cached_grid("sq", squares, a, b, folder=tmp_path)
    assert len(CALLS) == 1  # read, not computed
    for x, y in zip(first, second):
        assert x.dtype == y.dtype and x.shape == y.shape
        assert x.tobytes() == y.tobytes()
        assert not y.flags.writeable


def test_other_inputs_or_arguments_are_other_files(tmp_path):
    a, b = np.linspace(0.1, 7.0, 13), np.linspace(-1.0, 1.0, 5)
    cached_grid("sq", squares, a, b, folder=tmp_path)
    cached_grid("sq", squares, a, b[:4], folder=tmp_path)
    out = cached_grid("sq", squares, a, b, folder=tmp_path, power=3)
    assert len(CALLS) == 3 and len(list(tmp_path.glob("sq-*.npz"))) == 3
    assert np.array_equal(out[0], np.sqrt(a) ** 3)


def test_a_broken_file_is_computed_again_and_replaced(tmp_path):
    a, b = np.arange(1.0, 4.0), np.arange(2.0)
    cached_grid("sq", squares, a, b, folder=tmp_path)
    (path,) = tmp_path.glob("sq-*.npz")
    path.write_bytes(b"not a zip file")
    out = cached_grid("sq", squares, a, b, folder=tmp_path)
    assert len(CALLS) == 2
    assert np.array_equal(out[1], np.outer(a, b))
    cached_grid("sq", squares, a, b, folder=tmp_path)
    assert len(CALLS) == 2  # the replaced file is read


def test_an_unwritable_folder_or_no_folder_only_computes(tmp_path):
    a, b = np.arange(1.0, 4.0), np.arange(2.0)
    blocked = tmp_path / "file"
    blocked.write_text("a file where the folder should be")
    out = cached_grid("sq", squares, a, b, folder=blocked / "cache")
    assert np.array_equal(out[0], np.sqrt(a) ** 2) and len(CALLS) == 1
    cached_grid("sq", squares, a, b, folder=None)
    assert len(CALLS) == 2
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file"]  # nothing written anywhere


def test_the_folder_comes_from_the_environment(monkeypatch, tmp_path):
    monkeypatch.setenv(grid_cache.ENV, str(tmp_path / "c"))
    assert cache_dir() == tmp_path / "c"
    monkeypatch.setenv(grid_cache.ENV, "")
    assert cache_dir() is None
    monkeypatch.delenv(grid_cache.ENV)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert cache_dir() == tmp_path / "xdg" / "qpflip"


def test_the_cantilever_grid_read_back_is_the_integrated_grid(tmp_path):
    alpha, phi = np.linspace(0.0, 80.0, 9), np.linspace(0.0, np.pi, 7)
    integrated = _cantilever_grid_split(alpha, phi)
    cached_grid("cantilever", _cantilever_grid_split, alpha, phi, folder=tmp_path)
    read = cached_grid("cantilever", _cantilever_grid_split, alpha, phi, folder=tmp_path)
    for x, y in zip(integrated, read):
        assert x.tobytes() == y.tobytes()
