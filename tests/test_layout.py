"""The layer rule of docs/design.md sec. 5: the import contracts hold, and they can fail."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

import qpflip

ROOT = Path(__file__).resolve().parents[1]
SRC = Path(qpflip.__file__).resolve().parent
LINT = shutil.which("lint-imports") or str(Path(sys.executable).with_name("lint-imports"))


def _lint(cwd: Path, pythonpath: Path) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "PYTHONPATH": str(pythonpath)}
    return subprocess.run([LINT, "--no-cache"], cwd=cwd, env=env, capture_output=True, text=True, timeout=120)


def _copy_tree(tmp_path: Path) -> Path:
    """A copy of the package and of the contracts, importable from ``tmp_path/src``."""
    shutil.copytree(SRC, tmp_path / "src" / "qpflip", ignore=shutil.ignore_patterns("__pycache__"))
    config = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["importlinter"]
    lines = [f'[tool.importlinter]\nroot_package = "{config["root_package"]}"\n']
    for contract in config["contracts"]:
        lines.append("[[tool.importlinter.contracts]]")
        lines += [f"{key} = {value!r}".replace("'", '"') for key, value in contract.items()]
        lines.append("")
    (tmp_path / "pyproject.toml").write_text("\n".join(lines))
    return tmp_path / "src"


def test_contracts_hold_on_the_package() -> None:
    done = _lint(ROOT, SRC.parent)
    assert done.returncode == 0, done.stdout + done.stderr
    assert "0 broken" in done.stdout


@pytest.mark.parametrize(
    ("module", "forbidden", "contract"),
    [
        ("servo/qp.py", "qpflip.control.tactile", "servo imports nothing from control"),
        ("control/stages.py", "qpflip.sim.books", "control imports from backends only the protocol types"),
        ("vision/markers.py", "qpflip.control.shape", "vision imports nothing from control"),
        ("sim/page.py", "qpflip.backends.ur.status", "sim imports nothing from the hardware clients"),
        (
            "backends/sim.py",
            "qpflip.backends.xela.config",
            "the simulated backend imports nothing from the hardware",
        ),
    ],
)
def test_a_forbidden_import_breaks_its_contract(
    tmp_path: Path, module: str, forbidden: str, contract: str
) -> None:
    src = _copy_tree(tmp_path)
    target = src / "qpflip" / module
    target.write_text(target.read_text() + f"\nimport {forbidden}  # noqa: E402, F401\n")
    done = _lint(tmp_path, src)
    assert done.returncode != 0, done.stdout
    report = " ".join(done.stdout.split())  # lint-imports wraps long contract names
    head = report.split("Broken contracts")[0]
    verdict = next(word for word in head.split(contract, 1)[1].split() if word in ("KEPT", "BROKEN"))
    assert verdict == "BROKEN", done.stdout
    assert forbidden in report, done.stdout
