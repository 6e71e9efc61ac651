"""GateNet: its target encoding, its error terms, its checkpoint, and that it learns a known geometry."""

import numpy as np
import pytest
import torch

from bulletrace.vision.gate_net import (
    GateNet,
    decode_targets,
    encode_targets,
    gate_errors,
    load_gate_net,
    save_gate_net,
    train_gate_net,
)

pytestmark = pytest.mark.unit


def test_targets_round_trip():
    c = np.array([[0.5, -0.2, 6.0], [-2.0, 1.0, 3.0], [0.0, 0.0, 12.0]])
    np.testing.assert_allclose(decode_targets(encode_targets(c)), c, rtol=1e-5)


def test_gate_errors_in_the_ladder_terms():
    true = np.array([[0.0, 0.0, 10.0]] * 4)
    tilt = np.radians(2.0)
    pred = np.array([[0.0, 0.0, 11.0], [0.0, 0.0, 9.0], [10 * np.sin(tilt), 0.0, 10 * np.cos(tilt)],
                     [0.0, 0.0, 10.0]])
    e = gate_errors(pred, true)
    assert e["range_rms"] == pytest.approx(np.sqrt(0.02 / 4), rel=1e-6)  # two of four 10 % off
    assert e["bearing_rms_deg"] == pytest.approx(np.sqrt(4.0 / 4), rel=1e-4)  # one of four 2° off


def test_checkpoint_round_trip_and_damage(tmp_path):
    torch.manual_seed(0)
    net = GateNet((30, 40))
    path = save_gate_net(tmp_path / "g.pt", net, {"note": "test"})
    again = load_gate_net(path)
    x = torch.randint(0, 255, (2, 30, 40, 3), dtype=torch.uint8)
    net.eval()
    torch.testing.assert_close(again(x), net(x), atol=1e-6, rtol=1e-5)
    ckpt = torch.load(path, weights_only=True)
    ckpt["state_dict"]["head.4.bias"] += 1.0  # edited after saving
    torch.save(ckpt, tmp_path / "bad.pt")
    with pytest.raises(ValueError, match="does not match its sha256"):
        load_gate_net(tmp_path / "bad.pt")
    (tmp_path / "junk.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(ValueError, match="expected a GateNet checkpoint .pt; it is not a torch file"):
        load_gate_net(tmp_path / "junk.pt")


def _square_frames(n: int, rng: np.random.Generator):
    """Frames (30×40) with a bright square whose pixel position is the centre's bearing and whose
    size falls with its range (a pinhole camera of focal length 40 px, a 1.5 m gate)."""
    f, h, w = 40.0, 30, 40
    c = np.column_stack([rng.uniform(-1.5, 1.5, n), rng.uniform(-1.0, 1.0, n), rng.uniform(3.0, 9.0, n)])
    frames = np.full((n, h, w, 3), 40, dtype=np.uint8)
    for i, (x, y, z) in enumerate(c):
        u, v, half = f * x / z + w / 2, f * y / z + h / 2, max(1.0, 0.5 * f * 1.5 / z)
        frames[i, max(0, int(v - half)):int(v + half) + 1, max(0, int(u - half)):int(u + half) + 1] = 230
    return frames, c


@pytest.mark.integration
def test_gate_net_learns_bearing_and_range_from_pixels():
    rng = np.random.default_rng(0)
    frames, c = _square_frames(700, rng)
    net, log = train_gate_net(frames[:560], c[:560], epochs=8, seed=0)
    e = gate_errors(net.measure(frames[560:]), c[560:])
    untrained = gate_errors(np.tile(c[:560].mean(0), (140, 1)), c[560:])
    assert log["best_val_loss"] < log["epochs"][0]["val_loss"]
    assert e["bearing_rms_deg"] < 0.5 * untrained["bearing_rms_deg"]
    assert e["range_rms"] < 0.6 * untrained["range_rms"]


def test_a_rung_controller_embeds_its_gate_net(tmp_path):
    """with_gate_net: the rung network flies with GateNet as its front end; the embedded net is
    covered by the controller's checksum, and a blind network without a rung is refused."""
    from bulletrace.control.controller import (
        CheckpointError,
        controller_checkpoint,
        load_controller,
        save_controller,
        with_gate_net,
    )
    from bulletrace.control.dda import DDAConfig, DDANet
    from bulletrace.vision.frontend import GateFrontEnd

    torch.manual_seed(0)
    rung = save_controller(tmp_path / "rung.pt", controller_checkpoint(DDANet(DDAConfig(branch="none",
                                                                                      privileged="loc10"))))
    gate = save_gate_net(tmp_path / "gate.pt", GateNet((30, 40)))
    out = with_gate_net(rung, gate, tmp_path / "vision.pt")
    ctrl = load_controller(out)
    assert isinstance(ctrl.front_end, GateFrontEnd) and ctrl.privileged.kind == "loc10"
    meas = ctrl.front_end(np.zeros((120, 160, 3), np.uint8), 0.0)
    assert meas["gate"].shape == (3,) and meas["gate_visible"].dtype == bool
    ckpt = torch.load(out, weights_only=True)
    ckpt["gate_net"]["state_dict"]["head.4.bias"] += 1.0
    torch.save(ckpt, tmp_path / "edited.pt")
    with pytest.raises(CheckpointError, match="damaged|sha256"):
        load_controller(tmp_path / "edited.pt")
    blind = save_controller(tmp_path / "blind.pt", controller_checkpoint(DDANet(DDAConfig(branch="none"))))
    with pytest.raises(CheckpointError, match="not a ladder-rung controller"):
        with_gate_net(blind, gate, tmp_path / "x.pt")


def test_the_video_draws_the_measured_gate_where_the_camera_sees_it():
    """A centre on the optical axis, 5 m ahead, is drawn as a ring around the image centre."""
    from bulletrace.sim.camera_model import CameraConfig, CameraModel
    from bulletrace.viz.flight_plots import _draw_gate_measurement

    cam = CameraModel(CameraConfig(width=160, height=120))
    centre_body = cam.R_body_cam @ np.array([0.0, 0.0, 5.0]) + cam.mount
    frame = np.zeros((120, 160, 3), np.uint8)
    _draw_gate_measurement(frame, centre_body, True, cam.K)
    ys, xs = np.nonzero(frame.any(axis=2))
    ring = xs < 95  # the range label starts right of the ring (radius 14 px here)
    assert abs(np.mean(xs[ring]) - 79.5) < 3 and abs(np.mean(ys[ring]) - 59.5) < 4


def test_a_gate_net_controller_flies_with_the_camera_its_gate_net_saw(tmp_path):
    """fly/versus set the camera of a controller that embeds a GateNet from the GateNet's training
    frames (here 120×160 recorded in its info), at the network's rate; others keep what is given."""
    from bulletrace.control.controller import controller_checkpoint, save_controller, with_gate_net
    from bulletrace.control.dda import DDAConfig, DDANet
    from bulletrace.evaluation.fly import trained_camera

    torch.manual_seed(0)
    rung = save_controller(tmp_path / "rung.pt", controller_checkpoint(DDANet(DDAConfig(branch="none",
                                                                                      privileged="gate10"))))
    gate = save_gate_net(tmp_path / "gate.pt", GateNet((30, 40)), {"probe": {"width": 160, "height": 120}})
    vision = with_gate_net(rung, gate, tmp_path / "vision.pt")
    assert trained_camera(str(vision), 400, 300, 15.0, echo=False) == (160, 120, 25.0)
    assert trained_camera(str(rung), 400, 300, 15.0, echo=False) == (400, 300, 15.0)
    assert trained_camera("expert", 400, 300, 15.0) == (400, 300, 15.0)


def test_a_tracks_controller_flies_with_the_camera_of_its_dagger_run(tmp_path, capsys):
    """A tracks controller flies at the size and rate its DAgger run recorded (the tracker reads the
    frame as rendered), said in one line when it replaces a camera asked for (left to the
    controller, None: nothing to say); an image controller, and a tracks checkpoint that records
    no camera, fly as given."""
    from bulletrace.control.controller import controller_checkpoint, save_controller
    from bulletrace.control.dda import DDAConfig, DDANet
    from bulletrace.evaluation.fly import trained_camera

    run = {"round": 4, "config": {"width": 200, "height": 150, "camera_hz": 20.0}}
    paths = {}
    for name, branch, info in (("tracks", "tracks", run), ("image", "image", run), ("bare", "tracks", None)):
        torch.manual_seed(0)
        paths[name] = str(save_controller(tmp_path / f"{name}.pt",
                                          controller_checkpoint(DDANet(DDAConfig(branch=branch)), info=info)))
    assert trained_camera(paths["tracks"], 400, 300, 15.0) == (200, 150, 20.0)
    assert "camera: 200x150 at 20 Hz, the camera this controller was trained with" in capsys.readouterr().out
    assert trained_camera(paths["tracks"], None, None, None) == (200, 150, 20.0)
    assert capsys.readouterr().out == ""
    assert trained_camera(paths["image"], None, None, None) == (400, 300, 15.0)
    assert trained_camera(paths["image"], 400, 300, 15.0) == (400, 300, 15.0)
    assert trained_camera(paths["bare"], 320, 240, 15.0) == (320, 240, 15.0)
    assert capsys.readouterr().out == ""


def test_a_rung_network_can_be_fed_another_input_of_its_size(tmp_path):
    """with_gate_net(privileged=...): the gate10 network fed the map localiser's gate centre, with
    or without a GateNet; a size mismatch and a request that changes nothing are refused."""
    from bulletrace.control.controller import controller_checkpoint, load_controller, save_controller, with_gate_net
    from bulletrace.control.dda import DDAConfig, DDANet

    torch.manual_seed(0)
    rung = save_controller(tmp_path / "rung.pt", controller_checkpoint(DDANet(DDAConfig(branch="none",
                                                                                      privileged="gate10"))))
    fed = load_controller(with_gate_net(rung, None, tmp_path / "fed.pt", privileged="gatemap10"))
    assert fed.privileged.kind == "gatemap10" and fed.front_end is None
    assert fed.checkpoint_info["trained_on"] == "gate10"
    gate = save_gate_net(tmp_path / "gate.pt", GateNet((30, 40)))
    both = load_controller(with_gate_net(rung, gate, tmp_path / "both.pt", privileged="gatemap10"))
    assert both.privileged.kind == "gatemap10" and both.front_end is not None
    torch.testing.assert_close(dict(both.net.state_dict()), dict(load_controller(rung).net.state_dict()))
    with pytest.raises(ValueError, match="nothing to change"):
        with_gate_net(rung, None, tmp_path / "x.pt")
    with pytest.raises(ValueError, match="values"):
        with_gate_net(rung, None, tmp_path / "x.pt", privileged="none")


def test_small_frames_are_enlarged_for_the_video_and_the_ring_follows():
    """A 160×120 flight's overlay frames are 320×240; a centre on the optical axis is ringed at the
    enlarged image's centre."""
    from bulletrace.sim.camera_model import CameraConfig, CameraModel
    from bulletrace.types import Episode
    from bulletrace.viz.flight_plots import controller_overlay

    cam = CameraModel(CameraConfig(width=160, height=120))
    centre = (cam.R_body_cam @ np.array([0.0, 0.0, 5.0]) + cam.mount).astype(np.float32)
    n = 2
    ep = Episode(t=np.arange(n) * 0.04, state=np.zeros((n, 13)), reference=np.zeros((n, 13)),
                 command=np.zeros((n, 4)), expert_command=np.zeros((n, 4)), policy_command=np.zeros((n, 4)),
                 expert_acting=np.zeros(n, bool), frame_t=np.arange(n) * 0.04,
                 frames=np.zeros((n, 120, 160, 3), np.uint8), events={"gate_times": []},
                 label_fresh=np.zeros(n, bool), solve_ok=np.ones(n, bool),
                 front_end={"gate": np.tile(centre, (n, 1)), "gate_visible": np.ones(n, bool)})
    frames = controller_overlay(ep, cam.K, 10, "x")
    assert frames[0].shape == (240, 320, 3)
    lower = frames[0][60:].any(axis=2)  # below the HUD
    ys, xs = np.nonzero(lower)
    ring = xs < 190
    assert abs(np.mean(xs[ring]) - 159.5) < 6 and abs(np.mean(ys[ring]) + 60 - 119.5) < 8


def test_a_visual_branch_on_a_gate_rung_flies_with_both_front_ends(tmp_path):
    """The comparison's controllers (ours): an image-branch network trained on a gate rung, with
    GateNet beside its front end: one frame gives both outputs, the camera is its DAgger run's (not
    GateNet's), and a rung without a recorded training camera is refused."""
    from bulletrace.control.controller import (
        CheckpointError,
        controller_checkpoint,
        load_controller,
        save_controller,
        with_gate_net,
    )
    from bulletrace.control.dda import DDAConfig, DDANet
    from bulletrace.evaluation.fly import trained_camera
    from bulletrace.vision.frontend import CombinedFrontEnd

    torch.manual_seed(0)
    net = DDANet(DDAConfig(branch="image", privileged="gate10", image_size=(30, 40)))
    camera = {"width": 200, "height": 150, "camera_hz": 25.0}
    rung = save_controller(tmp_path / "rung.pt", controller_checkpoint(net, info={"config": camera}))
    gate = save_gate_net(tmp_path / "gate.pt", GateNet((30, 40)), {"probe": {"width": 160, "height": 120}})
    vision = with_gate_net(rung, gate, tmp_path / "vision.pt", privileged="gatemap10")
    ctrl = load_controller(vision)
    assert isinstance(ctrl.front_end, CombinedFrontEnd) and ctrl.privileged.kind == "gatemap10"
    out = ctrl.front_end(np.full((150, 200, 3), 90, np.uint8), 0.0)
    assert out["image"].shape == (30, 40, 3) and out["gate"].shape == (3,) and out["gate_visible"].dtype == bool
    assert trained_camera(str(vision), 400, 300, 15.0, echo=False) == (200, 150, 25.0)
    bare = save_controller(tmp_path / "bare.pt", controller_checkpoint(net))
    with pytest.raises(CheckpointError, match="no training camera"):
        with_gate_net(bare, gate, tmp_path / "x.pt")
