"""Shared test scaffolding (not part of the library)."""

from __future__ import annotations

import numpy as np

from bulletrace.geometry import GRAVITY


class HoverPolicy:
    """Constant level-hover command (c = g, ω = 0) at ``rate_hz`` (a :class:`bulletrace.types.Policy`)."""

    def __init__(self, rate_hz: float = 100.0):
        self.rate_hz = rate_hz

    def reset(self) -> None:
        pass

    def act(self, obs) -> np.ndarray:
        return np.array([GRAVITY, 0.0, 0.0, 0.0])


def tool(name: str):
    """The module of ``tools/<name>.py`` (its ``build_parser`` and ``main``), loaded from the checkout."""
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parent.parent / "tools" / f"{name}.py"
    spec = importlib.util.spec_from_file_location(f"tool_{name}", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod
