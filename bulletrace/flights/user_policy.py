"""A researcher's own controller, flown under the study's protocol: ``fly --policy pkg.module:factory``.

``factory()`` (no arguments) returns an object of the :class:`bulletrace.types.Policy` protocol:

- ``rate_hz`` (float, Hz): how often the rollout asks it for a command;
- ``reset()``: called at the start of every flight;
- ``act(obs) -> (4,)``: the command (collective thrust m/s², body rates ωx, ωy, ωz rad/s, body FLU)
  for an :class:`bulletrace.types.Observation`: ``t`` (s, the reference's clock), ``state`` (13:
  position m, attitude quaternion wxyz, velocity m/s (world ENU), body rates rad/s — ground truth or
  the EKF's estimate), ``reference`` (the lap), ``front_end`` (its front end's outputs, if any),
  ``next_gate`` (the race's next gate);
- optional: ``front_end`` (a :class:`bulletrace.types.FrontEnd`: the camera is rendered and it runs on
  every frame), ``use_track(track)`` (called with the flight's :class:`bulletrace.sim.track.Track`).

The expert flies the first 0.5 s of each flight (the lead-in) as for every controller; the policy is
asked every tick from the start. A policy that raises, or returns anything but 4 finite numbers, stops
the job with one line naming it (:class:`PolicyError`).
"""

from __future__ import annotations

import hashlib
import importlib
import importlib.util
import re
from typing import Any

import numpy as np

from bulletrace.types import checked_command

PREFIX = "policy:"
"""A policy reference where a checkpoint goes: ``policy:pkg.module:factory``."""

_REF = re.compile(r"^[A-Za-z_][\w.]*:[A-Za-z_]\w*$")


class PolicyError(ValueError):
    """A user policy that cannot be loaded or that misbehaves (the message names it)."""


def is_policy(checkpoint: str | None) -> bool:
    """Whether a checkpoint argument is a policy reference (``policy:…``)."""
    return isinstance(checkpoint, str) and checkpoint.startswith(PREFIX)


def policy_ref(text: str) -> str:
    """``pkg.module:factory`` as the checkpoint argument ``policy:pkg.module:factory``; PolicyError else."""
    if not _REF.match(text):
        raise PolicyError(f"--policy {text}: expected package.module:factory (a function returning a Policy)")
    return PREFIX + text


def _parts(ref: str) -> tuple[str, str]:
    module, _, factory = ref.removeprefix(PREFIX).partition(":")
    return module, factory


def source_sha256(ref: str) -> str:
    """SHA-256 of the policy's module source (what a re-run compares: changed code flies again)."""
    module, _ = _parts(ref)
    try:
        spec = importlib.util.find_spec(module)
    except (ImportError, ValueError) as e:
        raise PolicyError(f"policy {ref.removeprefix(PREFIX)}: cannot import {module}: {e}") from None
    if spec is None or not spec.origin or not spec.has_location:
        raise PolicyError(f"policy {ref.removeprefix(PREFIX)}: no module {module} on the path")
    with open(spec.origin, "rb") as f:
        return hashlib.sha256(f.read()).hexdigest()


def load_policy(ref: str) -> CheckedPolicy:
    """Import ``pkg.module``, call ``factory()`` and check what it returns (PolicyError naming it)."""
    module, factory = _parts(ref)
    name = ref.removeprefix(PREFIX)
    try:
        mod = importlib.import_module(module)
    except Exception as e:  # user code: any failure is one line
        raise PolicyError(f"policy {name}: importing {module} raised {type(e).__name__}: {e}") from None
    make = getattr(mod, factory, None)
    if not callable(make):
        raise PolicyError(f"policy {name}: {module} has no function {factory}")
    try:
        policy = make()
    except Exception as e:
        raise PolicyError(f"policy {name}: {factory}() raised {type(e).__name__}: {e}") from None
    missing = [a for a in ("rate_hz", "reset", "act") if not hasattr(policy, a)]
    if missing:
        raise PolicyError(f"policy {name}: {factory}() returned {type(policy).__name__}, which lacks "
                          f"{', '.join(missing)} (see bulletrace.types.Policy)")
    rate = getattr(policy, "rate_hz", None)
    if not isinstance(rate, (int, float)) or not np.isfinite(rate) or not 0 < rate <= 1000:
        raise PolicyError(f"policy {name}: rate_hz {rate!r}: expected a number of Hz in (0, 1000]")
    return CheckedPolicy(policy, name)


class CheckedPolicy:
    """A user policy whose every command is checked (4 finite numbers) and whose errors name it."""

    def __init__(self, policy: Any, name: str):
        self.policy, self.name = policy, name
        self.rate_hz = float(policy.rate_hz)
        self.front_end = getattr(policy, "front_end", None)

    def use_track(self, track: Any) -> None:
        """Pass the flight's track to the policy when it asks for one."""
        if hasattr(self.policy, "use_track"):
            self.policy.use_track(track)

    def reset(self) -> None:
        """Reset the policy; an exception is a PolicyError naming it."""
        try:
            self.policy.reset()
        except Exception as e:
            raise PolicyError(f"policy {self.name}: reset() raised {type(e).__name__}: {e}") from None

    def act(self, obs: Any) -> np.ndarray:
        """The policy's command, checked: 4 finite numbers, else a PolicyError naming it and the time."""
        try:
            cmd = self.policy.act(obs)
        except Exception as e:
            raise PolicyError(f"policy {self.name}: act() at t = {obs.t:.2f} s raised "
                              f"{type(e).__name__}: {e}") from None
        try:
            return checked_command(np.asarray(cmd, dtype=float).reshape(-1))
        except (TypeError, ValueError):
            raise PolicyError(f"policy {self.name}: act() at t = {obs.t:.2f} s returned {cmd!r}: expected 4 finite "
                              "numbers (collective thrust m/s², body rates rad/s)") from None
