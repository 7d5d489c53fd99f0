"""Public names of a package imported on first use (PEP 562), so that importing the package, or
one of its modules, loads none of the others (issue 15: the fake UR server needs only
``qpflip.backends.ur.status``, and ``import qpflip`` needs neither numpy nor Pinocchio)."""

from __future__ import annotations

import importlib
import sys
from collections.abc import Callable, Iterable
from typing import Any


def lazy_exports(
    package: str, names: dict[str, str], submodules: Iterable[str] = ()
) -> tuple[Callable[[str], Any], Callable[[], list[str]]]:
    """``__getattr__`` and ``__dir__`` for ``package``.

    Args:
        package: The package's ``__name__``.
        names: Public name -> the module that defines it.
        submodules: Subpackages reachable as attributes before they are imported
            (``qpflip.servo`` after ``import qpflip``).

    Returns:
        The two module-level functions; a name is imported once, then cached in the package.
    """
    subs = frozenset(submodules)

    def __getattr__(name: str) -> Any:
        module = names.get(name)
        if module is None:
            if name not in subs:
                raise AttributeError(f"module {package!r} has no attribute {name!r}")
            return importlib.import_module(f"{package}.{name}")
        value = getattr(importlib.import_module(module), name)
        setattr(sys.modules[package], name, value)  # later look-ups skip this function
        return value

    def __dir__() -> list[str]:
        return sorted(set(vars(sys.modules[package])) | set(names))

    return __getattr__, __dir__
