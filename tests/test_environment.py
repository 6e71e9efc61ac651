"""The installed versions are the tested ones pinned in constraints.txt."""

from __future__ import annotations

import importlib.metadata
import re
from pathlib import Path

import pytest

pytestmark = pytest.mark.unit  # make test-fast

CONSTRAINTS = Path(__file__).resolve().parent.parent / "constraints.txt"
_PIN = re.compile(r"^([A-Za-z0-9][A-Za-z0-9._-]*)==([A-Za-z0-9.!+_-]+)$")


def _pins() -> dict[str, str]:
    pins = {}
    for n, raw in enumerate(CONSTRAINTS.read_text().splitlines(), 1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        m = _PIN.match(line)
        assert m, f"constraints.txt:{n}: not an exact pin 'name==version': {raw!r}"
        pins[m.group(1)] = m.group(2)
    return pins


def _matches(installed: str, pinned: str) -> bool:
    """PEP 440 '==': a pin without a local label (+cpu, +cu128) ignores the installed one's."""
    return installed == pinned or ("+" not in pinned and installed.split("+", 1)[0] == pinned)


def test_constraints_pin_what_results_depend_on():
    pins = {name.lower().replace("_", "-"): v for name, v in _pins().items()}
    for name in ("numpy", "scipy", "opencv-python-headless", "casadi", "pybullet", "torch"):
        assert name in pins, f"constraints.txt does not pin {name}"


@pytest.mark.parametrize("name,pinned", sorted(_pins().items()))
def test_installed_version_is_pinned_version(name, pinned):
    try:
        installed = importlib.metadata.version(name)
    except importlib.metadata.PackageNotFoundError:
        pytest.fail(f"{name} is pinned in constraints.txt but not installed")
    assert _matches(installed, pinned), (
        f"{name} {installed} installed, constraints.txt pins {pinned}: "
        "reinstall with `pip install -c constraints.txt -e '.[dev]'` (or `make`)")


def test_version_match_rule():
    assert _matches("2.13.0+cpu", "2.13.0") and _matches("2.13.0", "2.13.0")
    assert not _matches("2.13.1", "2.13.0") and not _matches("2.13.0", "2.13.0+cpu")
    assert not _matches("5.1.0.95", "5.1.0")
