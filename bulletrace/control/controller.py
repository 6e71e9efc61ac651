"""A trained DDA network as a rollout policy, and its checkpoint file.

:class:`DDAController` runs at the network rate (25 Hz by default). At every tick it builds
the step's inputs from the observation — :func:`bulletrace.control.dda_inputs.state_features` of
the state and of the reference at that time, and its branch's front-end output for the
latest frame — pushes them into its :class:`~bulletrace.control.dda_inputs.History` and runs the
network on the window. At the start of a flight (``reset``) the history is empty, so the
first window is the first step repeated (the rule of :func:`window_indices`). Its
``front_end`` is what the rollout runs on each frame.

A controller checkpoint (``torch.save`` of a plain dict, read with ``weights_only=True``)::

    kind "bulletrace.dda_controller", format 2, config (DDAConfig), state_dict (weights and
    normalisation), attention (the attention network it needs, embedded: model_config and
    state_dict) with attention_sha256, versions (bulletrace, torch), info (training record),
    sha256 (:func:`controller_sha256`: every field above, weights and config included)

Reading checks the checksum (a damaged file that still unpickles is refused, naming it) and
refuses non-finite weights. Format 1 (no ``sha256``) is still read, with a warning.
:func:`load_controller` rebuilds the policy from that file alone.
"""

from __future__ import annotations

import hashlib
import io
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import torch

from bulletrace import version
from bulletrace.config import ConfigError, from_mapping
from bulletrace.control.dda import VISUAL_KEY, DDAConfig, DDANet
from bulletrace.control.dda_inputs import History, state_features
from bulletrace.control.privileged import PrivilegedInput, privileged_dim
from bulletrace.files import (
    CheckpointError,
    content_sha256,
    load_checkpoint_object,
    non_finite,
    verify_checkpoint,
    write_bytes_atomic,
)
from bulletrace.trajectory import reference_state
from bulletrace.types import Observation
from bulletrace.vision.frontend import CombinedFrontEnd, GateFrontEnd, make_front_end

CONTROLLER_KIND = "bulletrace.dda_controller"
CONTROLLER_FORMAT = 2
READABLE_FORMATS = (1, 2)  # 1: before the checkpoint's own sha256


def _versions() -> dict[str, str]:

    return {"bulletrace": version(), "torch": str(torch.__version__)}


def slim_attention_checkpoint(ckpt: dict[str, Any]) -> dict[str, Any]:
    """What the encoder needs of an attention-net checkpoint (no optimiser, no history)."""
    keep = ("kind", "format_version", "bulletrace_version", "model_config", "input_size", "mean", "std",
            "state_dict", "sha256")
    return {k: ckpt[k] for k in keep if k in ckpt}


def attention_hash(ckpt: dict[str, Any]) -> str:
    """SHA-256 of an attention checkpoint's weights (names, shapes and values, in name order)."""
    h = hashlib.sha256()
    for name in sorted(ckpt["state_dict"]):
        t = ckpt["state_dict"][name].detach().cpu().contiguous()
        h.update(name.encode())
        h.update(str(tuple(t.shape)).encode())
        h.update(t.numpy().tobytes())
    return h.hexdigest()


def controller_checkpoint(net: DDANet, attention: dict[str, Any] | None = None,
                          info: dict[str, Any] | None = None, gate_net: dict[str, Any] | None = None
                          ) -> dict[str, Any]:
    """The checkpoint dict of ``net`` (attention: the attention checkpoint the branch needs;
    gate_net: a GateNet checkpoint that measures a ladder rung's gate input from the camera).
    """
    if gate_net is not None and net.config.privileged == "none":
        raise ValueError("a GateNet front end only serves a network trained on a gate rung (privileged input)")
    if net.config.branch == "attention" and attention is None:
        raise ValueError("an attention controller's checkpoint must carry its attention network")
    att = slim_attention_checkpoint(attention) if attention is not None else None
    ckpt = {"kind": CONTROLLER_KIND, "format_version": CONTROLLER_FORMAT, "config": net.config.to_dict(),
            "state_dict": {k: v.detach().cpu().contiguous() for k, v in net.state_dict().items()},
            "attention": att, "attention_sha256": attention_hash(att) if att is not None else None,
            "versions": _versions(), "info": dict(info or {})}
    if gate_net is not None:
        ckpt["gate_net"] = gate_net
    ckpt["sha256"] = controller_sha256(ckpt)
    return ckpt


def controller_sha256(ckpt: dict[str, Any]) -> str:
    """SHA-256 of a controller checkpoint's content: every field but ``sha256`` itself and the
    reader's own ``_``-prefixed notes (see :func:`bulletrace.files.content_sha256`).
    """
    return content_sha256({k: v for k, v in ckpt.items() if k != "sha256" and not str(k).startswith("_")})


def save_controller(path: str | Path, ckpt: dict[str, Any]) -> Path:
    """Write a checkpoint dict atomically (temporary name, then rename); its ``sha256`` is
    (re)computed, so a dict changed after :func:`controller_checkpoint` is saved consistently.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    ckpt = {k: v for k, v in ckpt.items() if not str(k).startswith("_")}
    ckpt["format_version"] = CONTROLLER_FORMAT
    ckpt["sha256"] = controller_sha256(ckpt)
    buf = io.BytesIO()
    torch.save(ckpt, buf)
    return write_bytes_atomic(path, buf.getvalue())


def read_controller_checkpoint(path: str | Path | dict[str, Any] | Any) -> dict[str, Any]:
    """Read and check a controller checkpoint; :class:`CheckpointError` names the file and what is wrong."""
    ckpt, where = load_checkpoint_object(path, "a controller checkpoint .pt")
    _check_header(ckpt, where)
    _check_checksum(ckpt, where)
    try:
        cfg = from_mapping(DDAConfig, ckpt["config"], where, "config.")
    except ConfigError as e:
        raise CheckpointError(str(e)) from None
    if cfg.branch == "attention":
        _check_embedded_attention(ckpt, where)
    if "gate_net" in ckpt:
        # here, not at the top: heavy (torch, PyBullet, SciPy) for a command's start
        from bulletrace.vision.gate_net import gate_net_from_checkpoint

        try:
            gate_net_from_checkpoint(ckpt["gate_net"], f"{where}: its GateNet")
        except ValueError as e:
            raise CheckpointError(str(e)) from None
    ckpt["_config"], ckpt["_where"] = cfg, where
    return ckpt


def _check_header(ckpt: Any, where: str) -> None:
    """A dict of the controller kind, a readable format, a config and a state_dict of tensors."""
    if not isinstance(ckpt, dict):
        raise CheckpointError(f"{where}: expected a controller checkpoint dict, got {type(ckpt).__name__}")
    kind = ckpt.get("kind")
    if kind != CONTROLLER_KIND:
        hint = " (an attention network: pass it as the attention checkpoint)" if kind == "attention_net" else ""
        raise CheckpointError(f"{where}: checkpoint kind is {kind!r}, expected {CONTROLLER_KIND!r}{hint}")
    fmt = ckpt.get("format_version")
    if fmt not in READABLE_FORMATS or isinstance(fmt, bool):
        raise CheckpointError(f"{where}: controller checkpoint format {fmt!r}, "
                              f"this bulletrace reads {', '.join(map(str, READABLE_FORMATS))}")
    for key in ("config", "state_dict"):
        if key not in ckpt:
            raise CheckpointError(f"{where}: controller checkpoint lacks the {key!r} field")
    sd = ckpt["state_dict"]
    if not isinstance(sd, dict) or not all(isinstance(k, str) and isinstance(v, torch.Tensor) for k, v in sd.items()):
        raise CheckpointError(f"{where}: its 'state_dict' is not a dict of parameter names to tensors")


def _check_checksum(ckpt: dict[str, Any], where: str) -> None:
    """Format 2 carries a sha256 of its content, which must match, and finite weights; format 1 has
    no checksum and is refused (damage could not be detected): the commands' ``--trust-unsigned``
    flies a signed copy of it.
    """
    if ckpt["format_version"] < 2:
        raise CheckpointError(f"{where}: a format-1 controller checkpoint carries no checksum, so damage cannot be "
                              "detected: refused. If you trust the file, pass --trust-unsigned (a signed copy is "
                              "flown), or re-save it with bulletrace.control.controller.save_controller")
    verify_checkpoint(ckpt, where, controller_sha256, "a controller checkpoint")


def _check_embedded_attention(ckpt: dict[str, Any], where: str) -> None:
    """An attention controller carries its attention network, finite and matching its hash."""
    att = ckpt.get("attention")
    if not isinstance(att, dict) or "state_dict" not in att:
        raise CheckpointError(f"{where}: an attention controller without its attention network "
                              "(field 'attention')")
    att_sd = att["state_dict"]
    if not isinstance(att_sd, dict) or not all(isinstance(v, torch.Tensor) for v in att_sd.values()):
        raise CheckpointError(f"{where}: its attention network's state_dict is not a dict of tensors")
    bad = non_finite(att_sd)
    if bad:
        raise CheckpointError(f"{where}: non-finite weights (NaN or inf) in the attention network: "
                              f"{', '.join(bad[:5])}")
    if ckpt.get("attention_sha256") != attention_hash(att):
        raise CheckpointError(f"{where}: the embedded attention network does not match attention_sha256 "
                              "(damaged file)")


def net_from_checkpoint(ckpt: dict[str, Any]) -> DDANet:
    """The DDANet of a checked checkpoint dict (see :func:`read_controller_checkpoint`), in eval mode."""
    net = DDANet(ckpt["_config"])
    try:
        net.load_state_dict(ckpt["state_dict"], strict=True)
    except RuntimeError as e:
        raise CheckpointError(f"{ckpt['_where']}: weights do not fit the {ckpt['_config'].branch} network: "
                              f"{str(e).splitlines()[0][:200]}") from None
    return net.eval()


class DDAController:
    """A DDA network flying at ``config.rate_hz``; a :class:`bulletrace.types.Policy`.

    Args:
        net: the trained network.
        front_end: what the rollout runs on each frame for this branch (None for ``none``).
        threads: torch threads used for inference (1 suits a worker per core).
        runtime: where the network's forward pass runs (:mod:`bulletrace.vision.inference`):
            ``auto`` (the default: ONNX Runtime when installed, else PyTorch), ``torch`` or
            ``onnxruntime``; the commands agree within float rounding (``tests/test_inference.py``).
            The network is exported when the controller first acts, and again at a flight's start
            (:meth:`reset`) when its weights have changed since (an in-place update, e.g. by a
            training step).
    """

    def __init__(self, net: DDANet, front_end: Any = None, threads: int | None = None, runtime: str = "auto"):
        # here, not at the top: heavy (torch, PyBullet, SciPy) for a command's start
        from bulletrace.vision.inference import resolve_runtime

        if runtime == "onnxruntime-int8":
            raise ValueError("the controller network runs in float32: runtime 'auto', 'torch' or 'onnxruntime'")
        self.runtime = resolve_runtime(runtime)
        self._ort: Any = None
        self._ort_version = -1
        self.net = net.eval()
        self.config = net.config
        self.rate_hz = float(net.config.rate_hz)
        self.front_end = front_end
        self.history = History(net.config.history)
        self.threads = threads
        self.last_inputs: dict[str, np.ndarray] | None = None
        self.checkpoint_info: dict[str, Any] = {}  # load_controller sets these from the file
        self.source: str | None = None
        kind = getattr(net.config, "privileged", "none")
        self.privileged = PrivilegedInput(kind) if kind != "none" else None
        self._seed_pending = True

    def use_track(self, track: Any) -> None:
        """The track a ladder rung measures its gates on (only rungs need it; others ignore it)."""
        if self.privileged is not None:
            self.privileged.track = track

    def reset(self) -> None:
        """Start a flight: an empty history and the rung's noise re-seeded from the first state."""
        self.history.reset()
        if self._ort is not None and self._weights_version() != self._ort_version:
            self._ort = None  # the weights changed since the export: export again at the first act
        self._seed_pending = True  # a rung's noise is seeded from the flight's first state

    def _state_inputs(self, obs: Observation) -> np.ndarray:
        ref = reference_state(obs.reference, obs.t)
        feats = state_features(obs.state, ref, self.config.position_input)
        if self.privileged is None:
            return feats
        if self._seed_pending:
            self.privileged.reset(int.from_bytes(np.asarray(obs.state, dtype=np.float64).tobytes()[:8], "little"))
            self._seed_pending = False
        fe = obs.front_end
        if fe is not None and "gate" in fe:  # a gate front end measures what the rung was trained on
            extra = self.privileged.measured(obs.state, ref, obs.next_gate, obs.t, fe["gate"], bool(fe["gate_visible"]))
        elif obs.onboard:
            raise ValueError(f"the {self.privileged.kind} input needs a gate measurement from the front end: on the "
                             "onboard state source nothing is simulated in its place (give the controller a GateNet)")
        else:
            extra = self.privileged(obs.state, ref, obs.next_gate, obs.t)
        return np.concatenate([feats, extra]).astype(np.float32)

    def step_inputs(self, obs: Observation) -> dict[str, np.ndarray]:
        """This tick's entry of the history: ``state`` (30,) and the branch's visual input."""
        if obs.reference is None:
            raise ValueError("a DDA controller flies along a reference: the rollout needs one")
        item = {"state": self._state_inputs(obs)}
        key = VISUAL_KEY.get(self.config.branch)
        if key is not None:
            if obs.front_end is None or key not in obs.front_end:
                raise ValueError(f"the {self.config.branch} controller needs '{key}' from its front end "
                                 "(run the rollout with the camera on)")
            item["visual"] = np.asarray(obs.front_end[key])
        return item

    def act(self, obs: Observation) -> np.ndarray:
        """The command (c m/s², body rates rad/s) for this tick's observation (pushed onto the history)."""
        self.history.push(self.step_inputs(obs))
        win = self.history.window()
        self.last_inputs = win
        if self.threads is not None and torch.get_num_threads() != self.threads:
            torch.set_num_threads(self.threads)
        with torch.inference_mode():
            state = torch.from_numpy(win["state"][None])
            visual = torch.from_numpy(np.ascontiguousarray(win["visual"][None])) if "visual" in win else None
            args = (state,) if visual is None else (state, visual)
            if self.runtime == "onnxruntime":
                return self._ort_command(args)[0].double().numpy()
            return self.net.command(*args)[0].double().numpy()

    def _ort_command(self, args: tuple[torch.Tensor, ...]) -> torch.Tensor:
        """The network's command in ONNX Runtime, exported again when the weights changed in place
        (checked once a flight, in :meth:`reset`: 0.1 ms, too much for every tick).
        """
        # here, not at the top: heavy (torch, PyBullet, SciPy) for a command's start
        from bulletrace.vision.inference import OrtForward

        if self._ort is None or self._ort.shapes != tuple(tuple(a.shape) for a in args):
            self._ort = OrtForward(_Command(self.net), args, threads=self.threads or 1)  # a small net: one thread
            self._ort_version = self._weights_version()
        return self._ort(*args)

    def _weights_version(self) -> int:
        """The sum of the network's parameters' and buffers' version counters (every in-place write bumps one)."""
        return sum(t._version for t in self.net.state_dict(keep_vars=True).values())


class _Command(torch.nn.Module):
    """:meth:`DDANet.command` as a module's forward (what the ONNX export traces)."""

    def __init__(self, net: DDANet):
        super().__init__()
        self.net = net

    def forward(self, state: torch.Tensor, visual: torch.Tensor | None = None) -> torch.Tensor:
        return self.net.command(state, visual)


def load_controller(path: str | Path | dict[str, Any] | Any, camera_K: np.ndarray | None = None,
                    threads: int | None = None, runtime: str = "auto") -> DDAController:
    """A :class:`DDAController` from a checkpoint alone (its front end included).

    ``camera_K`` (3, 3): the intrinsics of the frames the tracks front end will see
    (required for the ``tracks`` branch); ``runtime``: where the network runs (:class:`DDAController`).
    """
    ckpt = read_controller_checkpoint(path)
    net = net_from_checkpoint(ckpt)
    branch = net.config.branch
    if branch == "tracks" and camera_K is None:
        raise ValueError("the tracks controller needs the camera intrinsics (camera_K)")
    front: Any = make_front_end(branch, camera_K if camera_K is not None else np.eye(3), ckpt.get("attention"),
                           (int(net.config.image_size[0]), int(net.config.image_size[1])),
                           net.config.attention_features, net.config.attention_runtime)
    if "gate_net" in ckpt:  # a rung network flying on the camera: GateNet measures its gate input
        # here, not at the top: heavy (torch, PyBullet, SciPy) for a command's start
        from bulletrace.vision.gate_net import gate_net_from_checkpoint

        gate = GateFrontEnd(gate_net_from_checkpoint(ckpt["gate_net"], ckpt["_where"]))
        front = gate if front is None else CombinedFrontEnd(front, gate)
    ctrl = DDAController(net, front, threads, runtime)
    ctrl.checkpoint_info = dict(ckpt.get("info") or {})
    ctrl.source = ckpt["_where"]
    return ctrl


def with_gate_net(rung: str | Path, gate_net: str | Path | None, out: str | Path, privileged: str | None = None
                  ) -> Path:
    """Write ``out``: the ladder-rung controller ``rung`` flying on the camera, its gate input
    measured by the GateNet in ``gate_net`` instead of simulated (both files checked).

    ``privileged``: fly the rung's network on another input of the same size (e.g. a ``gate10``
    network fed ``gatemap10``, the map localiser's gate centre); ``gate_net`` None keeps the input
    simulated (only with ``privileged``).
    """
    # here, not at the top: heavy (torch, PyBullet, SciPy) for a command's start
    from bulletrace.vision.gate_net import read_gate_net_checkpoint

    ckpt = read_controller_checkpoint(rung)
    net = net_from_checkpoint(ckpt)
    if net.config.privileged == "none":
        raise CheckpointError(f"{rung}: not a ladder-rung controller (its network has no gate input)")
    info = {**dict(ckpt.get("info") or {}), "rung": str(rung), "gate_net": None if gate_net is None else str(gate_net)}
    if privileged is not None:
        if privileged_dim(privileged) != privileged_dim(net.config.privileged):
            raise ValueError(f"input {privileged!r} has {privileged_dim(privileged)} values, the rung's network "
                             f"takes {privileged_dim(net.config.privileged)} ({net.config.privileged!r})")
        info["trained_on"] = net.config.privileged
        net.config = replace(net.config, privileged=privileged)
    elif gate_net is None:
        raise ValueError("nothing to change: give a GateNet, another input, or both")
    gate = read_gate_net_checkpoint(gate_net) if gate_net is not None else None
    if net.config.branch != "none":  # a visual branch flies on the camera it was trained with
        info["camera"] = _training_camera(ckpt, str(rung))
    return save_controller(out, controller_checkpoint(net, ckpt.get("attention"), info, gate_net=gate))


def _training_camera(ckpt: dict[str, Any], where: str) -> dict[str, Any]:
    """``width``, ``height`` (px) and ``camera_hz`` of the DAgger run that trained ``ckpt``."""
    cfg = (ckpt.get("info") or {}).get("config") or {}
    if not all(k in cfg for k in ("width", "height", "camera_hz")):
        raise CheckpointError(f"{where}: no training camera in its info (a DAgger checkpoint has one)")
    return {"width": int(cfg["width"]), "height": int(cfg["height"]), "camera_hz": float(cfg["camera_hz"])}


def trained_camera(checkpoint: str, width: int, height: int, camera_hz: float) -> tuple[int, int, float]:
    """(width, height, camera_hz) to fly ``checkpoint`` with.

    - A controller that embeds a GateNet sees the frames it was trained on, at the network's rate
      (a visual branch's network: the camera of its DAgger run, stored by :func:`with_gate_net`).
    - A ``tracks`` controller sees the camera of its DAgger run (its checkpoint's
      ``info.config``): the tracker reads the frame at the size it is rendered (feature spacing,
      the tracks' pixel noise) and at its rate (velocities, track counts).
    - Others (and ``expert``), and a checkpoint that records no camera, fly as given: the
      attention and image front ends resize every frame to their input.
    """
    if checkpoint == "expert":
        return width, height, camera_hz
    ckpt = read_controller_checkpoint(checkpoint)
    info = ckpt.get("info") or {}
    if "gate_net" in ckpt:
        # here, not at the top: heavy (torch, PyBullet, SciPy) for a command's start
        from bulletrace.vision.gate_net import camera_settings

        cam = info.get("camera") or camera_settings(ckpt, float(ckpt["_config"].rate_hz))
        return int(cam["width"]), int(cam["height"]), float(cam["camera_hz"])
    if ckpt["_config"].branch == "tracks":
        try:
            cam = _training_camera(ckpt, ckpt["_where"])
        except CheckpointError:  # not from a DAgger run: fly as given
            return width, height, camera_hz
        return cam["width"], cam["height"], cam["camera_hz"]
    return width, height, camera_hz
