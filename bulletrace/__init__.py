"""bulletrace: a PyBullet simulator and learning pipeline for vision-based drone racing."""

from __future__ import annotations

import os
import sys


def _import_pybullet_quietly() -> None:
    """Import pybullet with its build-time banner (printed by C code on stderr) suppressed."""
    if "pybullet" in sys.modules:
        return
    try:
        sys.stderr.flush()
        saved = os.dup(2)
    except (OSError, ValueError, AttributeError):  # no real stderr (embedded interpreter): import as is
        import pybullet  # noqa: F401
        return
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 2)
        import pybullet  # noqa: F401
    finally:
        os.dup2(saved, 2)
        os.close(saved)
        os.close(devnull)


_import_pybullet_quietly()


def version() -> str:
    """The installed bulletrace's version ("unknown" when run from a source tree without an install)."""
    try:
        from importlib.metadata import version as _dist_version

        return _dist_version("bulletrace")
    except Exception:  # not installed
        return "unknown"
