"""The packages' public names are imported on first use: a module of a subpackage loads no
numpy, ur_rtde or Pinocchio through the package files, and every exported name still resolves."""

from __future__ import annotations

import subprocess
import sys

import pytest

import qpflip
import qpflip.backends
import qpflip.backends.ur


def test_the_fake_ur_servers_imports_load_no_numpy_ur_rtde_or_pinocchio():
    code = (
        "import sys, qpflip, qpflip.backends.ur.status, qpflip.testing.fake_ur_server\n"
        "print(sorted(m for m in ('numpy', 'rtde_control', 'rtde_receive', 'pinocchio') if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]", out.stdout + out.stderr


@pytest.mark.parametrize("package", [qpflip, qpflip.backends, qpflip.backends.ur])
def test_every_exported_name_resolves_and_is_listed(package):
    for name in package.__all__:
        assert getattr(package, name) is not None
        assert name in dir(package)
    with pytest.raises(AttributeError, match="has no attribute 'not_a_name'"):
        package.not_a_name  # noqa: B018
