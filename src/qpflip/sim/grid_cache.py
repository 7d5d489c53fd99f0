"""A disk cache for the page model's tabulated elastica grid (issue 15).

Building the cantilever grid (:func:`qpflip.sim.elastica._cantilever_grid`, 241 x 181 RK4
integrations) costs 0.3-0.9 s in every process that simulates a page: each ``qpflip`` command,
each sweep worker, each test worker. The grid is a pure function of its inputs, so it is kept
in a file once computed and read back (~5 ms) by later processes.

- **Key**: a SHA-256 over the source text of the module that computes the grid, its input
  arrays (bytes, shape, dtype), its keyword arguments, and the numpy and Python versions. Any
  change to the code or the grid gives a new file; stale files are never read.
- **Where**: ``$QPFLIP_CACHE_DIR`` if set (an empty value turns the cache off), else
  ``$XDG_CACHE_HOME/qpflip``, else ``~/.cache/qpflip``.
- **Safety**: files are written to a temporary name and renamed (atomic: concurrent processes
  never read half a file) and read with ``allow_pickle=False``. A file that cannot be read, or
  holds other shapes, is recomputed and replaced; a folder that cannot be written leaves the
  computed grid in use. The values read back are the computed ones bit for bit (``.npy`` holds
  the IEEE doubles as they are; ``tests/test_grid_cache.py``).
"""

from __future__ import annotations

import hashlib
import inspect
import os
import sys
import tempfile
import zipfile
from collections.abc import Callable
from pathlib import Path

import numpy as np

__all__ = ["cache_dir", "cached_grid"]

ENV = "QPFLIP_CACHE_DIR"


def cache_dir() -> Path | None:
    """The cache folder (module doc), or None when ``$QPFLIP_CACHE_DIR`` is set empty."""
    if ENV in os.environ:
        value = os.environ[ENV]
        return Path(value).expanduser() if value else None
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "qpflip"


def _key(compute: Callable[..., tuple[np.ndarray, ...]], arrays: tuple[np.ndarray, ...], kwargs: dict) -> str:
    h = hashlib.sha256()
    module = inspect.getmodule(compute)
    h.update(inspect.getsource(module if module is not None else compute).encode())
    h.update(compute.__qualname__.encode())
    for a in arrays:
        a = np.ascontiguousarray(a)
        h.update(f"{a.dtype.str}{a.shape}".encode())
        h.update(a.tobytes())
    h.update(repr(sorted(kwargs.items())).encode())
    h.update(f"numpy {np.__version__} python {sys.version_info[:3]}".encode())
    return h.hexdigest()[:32]


def cached_grid(
    name: str,
    compute: Callable[..., tuple[np.ndarray, ...]],
    *arrays: np.ndarray,
    folder: Path | bool | None = True,
    **kwargs: object,
) -> tuple[np.ndarray, ...]:
    """``compute(*arrays, **kwargs)``, read from the cache when it holds it, else computed and
    stored there.

    Args:
        name: File name prefix (``<name>-<key>.npz``).
        compute: A pure function of ``arrays`` and ``kwargs`` returning a tuple of arrays, whose
            module's source text enters the key (so does its name).
        arrays: Its array inputs (part of the key).
        folder: Cache folder; True: :func:`cache_dir`; None or False: no cache (compute).
        kwargs: Its keyword inputs (part of the key; ``repr`` must be stable).

    Returns:
        The arrays, read-only.
    """
    where = cache_dir() if folder is True else (folder or None)
    path = None
    if where is not None:
        try:
            path = where / f"{name}-{_key(compute, arrays, kwargs)}.npz"
        except (OSError, TypeError):  # no source text (a frozen or zipped install): no cache
            path = None
    if path is not None and path.is_file():
        try:
            with np.load(path, allow_pickle=False) as data:
                out = tuple(data[f"arr_{i}"] for i in range(len(data.files)))
            if out:
                for a in out:
                    a.flags.writeable = False
                return out
        except (OSError, ValueError, KeyError, zipfile.BadZipFile, EOFError):
            pass  # unreadable or foreign: computed again and replaced below
    out = compute(*arrays, **kwargs)
    if path is not None:
        _store(path, out)
    for a in out:
        a.flags.writeable = False
    return out


def _store(path: Path, arrays: tuple[np.ndarray, ...]) -> None:
    """Write ``arrays`` to ``path`` atomically; an unwritable folder is left alone (no cache)."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=path.name, suffix=".tmp", dir=path.parent)
        try:
            with os.fdopen(fd, "wb") as fh:
                np.savez(fh, *arrays)
            os.replace(tmp, path)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
    except OSError:
        pass
