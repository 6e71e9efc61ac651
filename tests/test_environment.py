"""The installed environment is exactly requirements.lock: every distribution at its locked version."""

from __future__ import annotations

import importlib.metadata
import re
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.unit  # make test-fast

ROOT = Path(__file__).resolve().parent.parent
LOCK = ROOT / "requirements.lock"
CONSTRAINTS = ROOT / "constraints.txt"
_PIN = re.compile(r"^([A-Za-z0-9][A-Za-z0-9._-]*)==([A-Za-z0-9.!+_-]+)\s*(\\)?$")


def _norm(name: str) -> str:
    """PEP 503's normalised project name (PyYAML -> pyyaml, opencv_python_headless -> opencv-python-headless)."""
    return re.sub(r"[-_.]+", "-", name).lower()


def _lock_pins(text: str) -> dict[str, str]:
    """Name -> version of each requirement in a pip-compile lock; every one must be `name==version` with hashes."""
    pins: dict[str, str] = {}
    lines = text.splitlines()
    for n, raw in enumerate(lines, 1):
        if not raw or raw.startswith((" ", "#")):
            continue
        m = _PIN.match(raw)
        assert m, f"requirements.lock:{n}: not an exact pin 'name==version \\': {raw!r}"
        assert n < len(lines) and lines[n].strip().startswith("--hash=sha256:"), \
            f"requirements.lock:{n}: {m.group(1)} carries no hash"
        pins[_norm(m.group(1))] = m.group(2)
    return pins


def _constraint_pins() -> dict[str, str]:
    pins = {}
    for n, raw in enumerate(CONSTRAINTS.read_text().splitlines(), 1):
        line = raw.split("#", 1)[0].strip()
        if line:
            m = _PIN.match(line)
            assert m, f"constraints.txt:{n}: not an exact pin 'name==version': {raw!r}"
            pins[_norm(m.group(1))] = m.group(2)
    return pins


def _installed() -> dict[str, str]:
    """Every distribution in this interpreter's environment but the project itself."""
    return {_norm(d.metadata["Name"]): d.version for d in importlib.metadata.distributions()
            if _norm(d.metadata["Name"]) != "bulletrace"}


def _matches(installed: str, pinned: str) -> bool:
    """PEP 440 '==': a pin without a local label (+cpu, +cu128) ignores the installed one's."""
    return installed == pinned or ("+" not in pinned and installed.split("+", 1)[0] == pinned)


def _differences(installed: dict[str, str], pins: dict[str, str]) -> list[str]:
    out = [f"{n} {v} is installed, the lock does not pin it" for n, v in sorted(installed.items()) if n not in pins]
    out += [f"{n} {v} is installed, the lock pins {pins[n]}" for n, v in sorted(installed.items())
            if n in pins and not _matches(v, pins[n])]
    out += [f"{n} {pins[n]} is locked, not installed" for n in sorted(pins) if n not in installed]
    return out


def test_the_lock_pins_every_requirement_with_hashes_and_what_results_depend_on():
    pins = _lock_pins(LOCK.read_text())
    for name in ("numpy", "scipy", "opencv-python-headless", "casadi", "pybullet", "torch", "pip", "setuptools"):
        assert name in pins, f"requirements.lock does not pin {name}"
    for name, version in _constraint_pins().items():  # the tested versions are the locked ones
        assert name in pins and _matches(pins[name], version), (name, version, pins.get(name))


@pytest.mark.skipif(not (sys.prefix != sys.base_prefix and (Path(sys.prefix) / ".installed").exists()),
                    reason="runs in the .venv that `make` installs from the lock (its .installed stamp)")
def test_installed_environment_is_the_lock():
    problems = _differences(_installed(), _lock_pins(LOCK.read_text()))
    assert not problems, "; ".join(problems) + ": rebuild .venv from the lock with `make` (rm .venv/.installed)"


def test_differences_name_an_extra_a_wrong_version_and_a_missing_one():
    pins = _lock_pins("a==1.0 \\\n    --hash=sha256:00\nb==2.0+cpu \\\n    --hash=sha256:11\nc==3 \\\n"
                      "    --hash=sha256:22\n")
    assert pins == {"a": "1.0", "b": "2.0+cpu", "c": "3"}
    assert _differences({"a": "1.0", "b": "2.0+cpu", "c": "3"}, pins) == []
    got = _differences({"a": "1.1", "b": "2.0+cpu", "extra": "0.1"}, pins)
    assert got == ["extra 0.1 is installed, the lock does not pin it", "a 1.1 is installed, the lock pins 1.0",
                   "c 3 is locked, not installed"]
    with pytest.raises(AssertionError, match="carries no hash"):
        _lock_pins("a==1.0\nb==2 \\\n    --hash=sha256:00\n")
    with pytest.raises(AssertionError, match="not an exact pin"):
        _lock_pins("a>=1.0 \\\n    --hash=sha256:00\n")


def test_version_match_rule():
    assert _matches("2.13.0+cpu", "2.13.0") and _matches("2.13.0", "2.13.0")
    assert not _matches("2.13.1", "2.13.0") and not _matches("2.13.0", "2.13.0+cpu")
    assert not _matches("5.1.0.95", "5.1.0")
