"""A DAgger run's configuration: :class:`DaggerConfig`, its presets and the recipe helpers.

:func:`bulletrace.learning.dagger.train_dagger` runs one; ``bulletrace train-controller`` builds it from a
preset (:data:`PRESETS`) and its options. Units: times in s, command thresholds and noise in m/s² (c) and
rad/s (ω), positions in m.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from typing import Any

from bulletrace.config import ConfigError, FlightSettings, from_mapping
from bulletrace.control.dda import PRECISIONS, DDAConfig
from bulletrace.control.teachers import TEACHERS

# DaggerConfig fields added after study stages were first recorded: at these values a stage's
# recorded settings leave them out (evaluation.protocol.settings_of), so studies recorded before
# them still match (neither changes what an older run trained: bfloat16 is opt-in, validation reports).
ADDED_DAGGER_DEFAULTS: dict[str, Any] = {"train_precision": "float32", "val_samples_per_epoch": 1024}


@dataclass
class DaggerConfig(FlightSettings):
    """A DAgger run. Times in s, thresholds in m/s² (c) and rad/s (ω), noise the same units.

    The shared flight settings (:class:`bulletrace.config.FlightSettings`, with the paper's start
    perturbations; ``state_source: estimate``: network and expert fly, and the network learns, on
    the EKF). ``rollouts`` / ``epochs``: per round (a list, one entry per round). ``val_laps``:
    training laps whose flights are only used for validation. ``attention``: the attention
    checkpoint the ``attention`` branch needs. ``label_iterations``: SQP iterations of each label solve.
    """

    branch: str = "attention"
    rollouts: list[int] = field(default_factory=lambda: [30] * 5)
    epochs: list[int] = field(default_factory=lambda: [20] * 5)
    threshold: float = 1.0
    threshold_step: float = 0.5
    noise_p: float = 0.05
    noise_growth: float = 2.0
    noise_p_max: float = 0.3
    noise_c: float = 6.0
    noise_omega: float = 3.5
    expert_lead_s: float = 0.5  # the laps start at 17-19 m/s: 0.5 s back stays >= 0.9 m inside the arena
    flight_s: float = 0.0  # s flown after the lead; 0: to the end of the lap
    drop_error_m: float = 1.5
    takeover_m: float = 0.0  # 0: the paper's command threshold alone; else see DaggerMixer
    release_m: float = 0.0
    perturb_pos: float = 0.2
    perturb_vel: float = 0.5
    val_laps: list[str] = field(default_factory=lambda: ["train_15", "train_16", "train_17"])
    lr: float = 3e-4
    batch_size: int = 32
    grad_clip: float = 0.2
    max_samples_per_epoch: int = 0  # 0: every sample each epoch; else a random subset of this size
    # Validation samples scored after each epoch but a round's last (a fixed random subset per round;
    # 0: all); the last epoch, whose loss is the round's, scores every one. Reporting only.
    val_samples_per_epoch: int = 1024
    label_iterations: int = 10  # SQP iterations per label (stops at convergence, MPCConfig.sqp_tol)
    # The training step's arithmetic (control.dda.PRECISIONS): float32, or bfloat16 (ours, the image
    # branch only: its full-resolution convolutions in bfloat16; here its steps ~1.45x faster on two
    # threads, a round's training ~1.3x).
    train_precision: str = "float32"
    attention: str | None = None
    net: DDAConfig = field(default_factory=DDAConfig)
    # Track files whose training laps join the track's own in every round (e.g. random tracks,
    # bulletrace train-controller --random-tracks); their flights never go to validation.
    extra_tracks: list[str] = field(default_factory=list)
    # What the expert tracks when it labels (control.teachers): "time", the paper's time-indexed
    # reference; "line" (ours), the racing line fixed to the gates, from the drone's progress.
    teacher: str = "time"
    # A GateNet checkpoint (ours): the network flies on the camera, its rung's gate input measured by
    # GateNet in every flight and in the training rows (net.privileged names the rung); None: simulated.
    gate_net: str | None = None

    def validate(self, source: str = "<DaggerConfig>", prefix: str = "") -> None:
        """ConfigError naming ``source`` and the field for the first rule broken (see :meth:`_checks`)."""
        checks = self._checks()
        for i, (name, ok, expected) in enumerate(checks):
            if i == 3:  # after the rounds' lengths, as before: the flight settings shared with the evaluation
                self.validate_flight(source, prefix)
            if not ok:
                raise ConfigError(source, prefix + name, expected, getattr(self, name))
        self.net.validate(source, prefix + "net.")

    def _checks(self) -> list[tuple[str, bool, str]]:
        """(field, holds, what is expected) for every rule, in the order they are reported."""
        rounds = len(self.rollouts)
        checks = [("epochs", bool(self.rollouts) and rounds == len(self.epochs),
                   f"one entry per round, as rollouts ({rounds} rounds)"),
                  ("rollouts", all(n >= 1 for n in self.rollouts), "at least 1 flight per round"),
                  ("epochs", all(n >= 0 for n in self.epochs), "non-negative epochs per round")]
        checks += [(name, 0 <= getattr(self, name) <= 1e3, "a value in [0, 1000]")
                   for name in ("threshold", "threshold_step", "noise_c", "noise_omega", "expert_lead_s", "flight_s")]
        checks += [(name, 0 <= getattr(self, name) <= 1, "a probability in [0, 1]")
                   for name in ("noise_p", "noise_p_max")]
        checks += [
            ("noise_growth", self.noise_growth >= 1, "a factor >= 1"),
            ("takeover_m", 0 <= self.takeover_m <= 100, "0 (off) or a position error in m up to 100"),
            ("release_m", self.takeover_m <= 0 or 0 <= self.release_m < self.takeover_m,
             f"a position error in m in [0, takeover_m = {self.takeover_m})"),
            ("drop_error_m", self.drop_error_m > 0, "a positive error in m"),
            ("lr", 0 < self.lr < 1 and self.batch_size >= 1 and self.grad_clip > 0,
             "lr in (0, 1), batch_size >= 1, grad_clip > 0"),
            ("label_iterations", self.label_iterations >= 1, "at least 1"),
            ("val_samples_per_epoch", self.val_samples_per_epoch >= 0, "0 (every validation sample) or a count"),
            ("train_precision", self.train_precision in PRECISIONS, f"one of {', '.join(PRECISIONS)}"),
            ("train_precision", self.train_precision == "float32" or self.branch == "image",
             "float32 (bfloat16 is for the image branch only)"),
            ("extra_tracks", isinstance(self.extra_tracks, list)
             and all(isinstance(t, str) and t for t in self.extra_tracks), "a list of track files"),
            ("teacher", self.teacher in TEACHERS, f"one of {', '.join(TEACHERS)}"),
            ("net", self.net.branch == self.branch, f"a network config whose branch is {self.branch!r}"),
            ("attention", self.branch != "attention" or bool(self.attention),
             "the path of an attention checkpoint (the attention branch needs one)"),
            ("gate_net", self.gate_net is None or (self.branch == "none" and self.net.privileged != "none"),
             "None, or a GateNet checkpoint for a blind network trained on a gate rung (net.privileged)")]
        return checks

    def round_threshold(self, r: int) -> float:
        """The mixer's command threshold in round ``r``."""
        return self.threshold + self.threshold_step * r

    def round_noise_p(self, r: int) -> float:
        """The probability of a noisy expert command in round ``r`` (grows by ``noise_growth``, capped)."""
        return min(self.noise_p * self.noise_growth ** r, self.noise_p_max)


PRESETS: dict[str, dict[str, Any]] = {
    # The paper's schedule at full resolution (a GPU machine for the image branch).
    "paper": {"rollouts": [30] * 5, "epochs": [20] * 5, "width": 400, "height": 300,
              "net": {"image_size": [300, 400]}},
    # This 2-core machine: the paper's rounds and flights, epochs and samples per epoch capped, the
    # image branch at 30×40, dropout 0.5 on visual features. Why each: docs/experiments.md.
    "cpu": {"rollouts": [30] * 5, "epochs": [10] * 5, "max_samples_per_epoch": 12000,
            "net": {"image_size": [60, 80], "visual_dropout": 0.5},
            "per_branch": {"none": {"net": {"visual_dropout": 0.0}}, "tracks": {"max_samples_per_epoch": 6000},
                           "image": {"max_samples_per_epoch": 2000, "net": {"image_size": [30, 40]}}}},
    # Tests and smoke runs: one round of two short flights.
    "tiny": {"rollouts": [2], "epochs": [1], "width": 160, "height": 120, "camera_hz": 10.0,
             "label_iterations": 3, "flight_s": 3.0, "val_laps": [], "net": {"image_size": [24, 32]}},
}


def _with_branches(base: dict[str, Any], per_branch: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """``base`` (a preset) with ``per_branch`` merged into its per-branch settings (``net`` merged too)."""
    out = json.loads(json.dumps(base))
    for branch, extra in per_branch.items():
        mine = out.setdefault("per_branch", {}).setdefault(branch, {})
        net = {**mine.get("net", {}), **extra.get("net", {})}
        mine.update({k: v for k, v in extra.items() if k != "net"})
        if net:
            mine["net"] = net
    return out


# Ours: "cpu" with the speed levers that change what a visual branch sees (docs/bench.md, "DAgger
# rounds"): each camera at the size its front end reads (tracks and attention 200×150: the input of an
# encoder from the CPU attention preset, a paper-preset one's frames would be upscaled; the image
# branch 80×60, twice its input) and the attention encoder in 8 bits. A
# controller trained on it is a new row, not a faster copy of a "cpu" one; it flies on its own camera
# (bulletrace.control.controller.trained_camera). Bfloat16 training stays an option (--train-precision):
# it pays only on a CPU with native bfloat16.
PRESETS["cpu-fast"] = _with_branches(PRESETS["cpu"], {
    "tracks": {"width": 200, "height": 150},
    "attention": {"width": 200, "height": 150, "net": {"attention_runtime": "onnxruntime-int8"}},
    "image": {"width": 80, "height": 60},
})


def takeover_settings(takeover_m: float) -> dict[str, float]:
    """The position takeover's overrides (ours; how ``models/oracle.pt`` was trained): the expert takes
    over beyond ``takeover_m`` m from the point it tracks, until back within half of it, with the
    command threshold widened by 2 per round; 0: the paper's mixing rule alone (no overrides).
    """
    if takeover_m <= 0:
        return {}
    return {"takeover_m": float(takeover_m), "release_m": float(takeover_m) / 2, "threshold_step": 2.0}


def preset_config(preset: str, branch: str, **overrides: Any) -> DaggerConfig:
    """The DaggerConfig of ``preset`` for ``branch`` with fields replaced by ``overrides``."""
    if preset not in PRESETS:
        raise ValueError(f"unknown preset {preset!r}: expected one of {', '.join(PRESETS)}")
    d = json.loads(json.dumps(PRESETS[preset]))
    special = d.pop("per_branch", {}).get(branch, {})
    net = {**d.pop("net", {}), **special.pop("net", {}), **overrides.pop("net", {}), "branch": branch}
    d.update(special)
    d.update(overrides)
    d["branch"], d["net"] = branch, net
    return from_mapping(DaggerConfig, d, f"preset '{preset}'")
