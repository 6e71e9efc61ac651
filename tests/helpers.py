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
    """The module of command ``name`` (``fly``, ``make_track``, …: its ``build_parser`` and ``main``)."""
    from bulletrace.commands import load

    return load(name.replace("_", "-"))


def hover_factory() -> HoverPolicy:
    """A ``--policy helpers:hover_factory`` for the user-policy tests."""
    return HoverPolicy(50.0)


class _Bad(HoverPolicy):
    def __init__(self, cmd):
        super().__init__(50.0)
        self.cmd = cmd

    def act(self, obs) -> np.ndarray:
        if isinstance(self.cmd, Exception):
            raise self.cmd
        return self.cmd


def nan_factory():
    """A policy that returns NaN thrust."""
    return _Bad(np.array([np.nan, 0.0, 0.0, 0.0]))


def raising_factory():
    """A policy whose act raises."""
    return _Bad(RuntimeError("my controller broke"))


def short_factory():
    """A policy that returns three numbers."""
    return _Bad([9.81, 0.0, 0.0])


def no_act_factory():
    """Not a policy: no act()."""
    return object()


def boom_factory():
    """A factory that raises."""
    raise KeyError("weights.zip")


def signal_name(returncode: int) -> str:
    """How a subprocess ended, from its return code: ``signal SIGKILL`` or ``exit code 1``."""
    import signal

    return f"signal {signal.Signals(-returncode).name}" if returncode < 0 else f"exit code {returncode}"
