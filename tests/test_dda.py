"""The DDA network, its history rule online and offline, and controller checkpoints."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from bulletrace.config import ConfigError
from bulletrace.control.controller import (
    CheckpointError,
    DDAController,
    controller_checkpoint,
    controller_sha256,
    load_controller,
    save_controller,
)
from bulletrace.control.dda import BRANCHES, DDAConfig, DDANet, PointNet, TemporalBranch
from bulletrace.control.dda_inputs import FrameWindows, History, state_features, window_indices
from bulletrace.flights.rollout import RolloutConfig, rollout
from bulletrace.geometry import quat_from_yaw
from bulletrace.learning.dagger_data import DaggerData
from bulletrace.sim.camera import CameraConfig
from bulletrace.sim.track import load_track
from bulletrace.sim.world import World, WorldConfig
from bulletrace.trajectory import load_lap
from bulletrace.vision.attention.net import AttentionNet, AttentionNetConfig, make_checkpoint
from bulletrace.vision.frontend import TracksFrontEnd

pytestmark = pytest.mark.unit  # make test-fast


def _visual(branch, B, H, gen):
    return {"tracks": torch.randn(B, H, 40, 5, generator=gen), "attention": torch.randn(B, H, 475, generator=gen),
            "image": torch.randint(0, 256, (B, H, 24, 32, 3), dtype=torch.uint8, generator=gen), "none": None}[branch]


@pytest.fixture(scope="module")
def attention_ckpt():
    torch.manual_seed(0)
    return make_checkpoint(AttentionNet(AttentionNetConfig(input_size=(60, 80))))


@pytest.mark.parametrize("branch", BRANCHES)
def test_every_branch_maps_a_window_to_four_commands(branch):
    gen = torch.Generator().manual_seed(1)
    net = DDANet(DDAConfig(branch=branch, image_size=(24, 32)))
    state, vis = torch.randn(5, 8, 30, generator=gen), _visual(branch, 5, 8, gen)
    out = net(state, vis)
    assert out.shape == (5, 4) and torch.isfinite(out).all()
    # The visual input matters (except for the blind branch), and so does the oldest step.
    if branch != "none":
        other = _visual(branch, 5, 8, torch.Generator().manual_seed(2))
        assert not torch.allclose(net(state, other), out)
        with pytest.raises(ValueError, match="needs its visual input"):
            net(state, None)
    older = state.clone()
    older[:, 0] += 1.0
    assert not torch.allclose(net(older, vis), out)
    cmd = net.command(state * 50, vis)  # far outside the training range: clipped to the limits
    assert (cmd[:, 0] >= 0).all() and (cmd[:, 0] <= 21.7).all() and (cmd[:, 1:].abs() <= 6.0).all()


def _grads(module, out):
    module.zero_grad(set_to_none=True)
    out.pow(2).sum().backward()
    return {n: p.grad.clone() for n, p in module.named_parameters()}


@pytest.mark.parametrize("in_dim", [30, 475])
def test_temporal_branch_equals_its_conv1d_modules_within_rounding(in_dim):
    """The matrix-product form equals the Conv1d modules holding its weights, values and gradients
    (the reference: the modules applied in turn, 'same' padding by one zero step after the newest).
    """
    torch.manual_seed(3)
    tb = TemporalBranch(in_dim, 8)
    x = torch.randn(6, 8, in_dim)
    fast = tb(x)
    ref = tb.dense(tb.conv(x.transpose(1, 2)))
    assert fast.shape == (6, 128)
    assert torch.allclose(fast, ref, atol=1e-5, rtol=1e-5)
    g_fast, g_ref = _grads(tb, tb(x)), _grads(tb, tb.dense(tb.conv(x.transpose(1, 2))))
    for name, g in g_ref.items():
        assert torch.allclose(g_fast[name], g, atol=1e-4, rtol=1e-4), name


def test_pointnet_with_its_last_layer_after_the_mean_equals_its_modules_within_rounding():
    torch.manual_seed(4)
    pn = PointNet(5)
    x = torch.randn(7, 40, 5)
    ref = pn.net(x.transpose(1, 2)).mean(dim=2)
    assert torch.allclose(pn(x), ref, atol=1e-5, rtol=1e-5)
    g_fast, g_ref = _grads(pn, pn(x)), _grads(pn, pn.net(x.transpose(1, 2)).mean(dim=2))
    for name, g in g_ref.items():
        assert torch.allclose(g_fast[name], g, atol=1e-4, rtol=1e-4), name


@pytest.mark.parametrize("branch", ["tracks", "attention", "image"])
def test_windows_as_distinct_frames_give_the_spelled_out_windows_command_and_gradients(branch):
    """Training's form (each distinct frame once, an index into them) is the same network as the
    windows spelled out step by step: values and every gradient within float rounding. The windows
    repeat frames as at 25 Hz ticks and a 15 Hz camera, and one frame is shared by two windows.
    """
    from bulletrace.bench.training import window_frames

    torch.manual_seed(5)
    net = DDANet(DDAConfig(branch=branch, image_size=(24, 32)))
    net.visual_mean.uniform_(0.0, 0.5) if branch != "image" else None  # normalisation is applied in both forms
    frames, index = np.unique(window_frames(6, 8, np.random.default_rng(2)), return_inverse=True)
    index = torch.from_numpy(index.reshape(6, 8))
    index[1, :3] = index[0, -1]  # a frame two windows share
    windows = FrameWindows(_visual(branch, len(frames), 1, torch.Generator().manual_seed(6))[:, 0], index)
    assert 4 <= len(torch.unique(index[2])) <= 6  # ~5 distinct frames in 8 steps
    state = torch.randn(6, 8, 30, generator=torch.Generator().manual_seed(7))
    ref = net(state, windows.full())
    fast = net(state, windows)
    assert torch.allclose(fast, ref, atol=1e-5, rtol=1e-5)
    assert not torch.allclose(net(state, FrameWindows(windows.frames, index.roll(1, dims=1))), ref)  # order counts
    g_fast, g_ref = _grads(net, net(state, windows)), _grads(net, net(state, windows.full()))
    for name, g in g_ref.items():
        assert torch.allclose(g_fast[name], g, atol=1e-4, rtol=1e-4), name
    assert max(float(g.abs().max()) for g in g_ref.values()) > 1e-3  # the gradients are not all zero


def test_the_image_branch_stacks_frames_oldest_first_channel_minor_laid_out_channels_last():
    """Channel 3s + c of the stacked input is colour c of step s (the order ``models/image.pt`` was
    trained on), laid out channels-last: the branch sees what the NCHW stacking gave it, exactly.
    """
    torch.manual_seed(6)
    net = DDANet(DDAConfig(branch="image", image_size=(24, 32)))
    seen = []
    net.visual_branch.register_forward_hook(lambda m, args, out: seen.append(args[0]))
    frames = torch.randint(0, 256, (3, 8, 24, 32, 3), dtype=torch.uint8, generator=torch.Generator().manual_seed(8))
    net(torch.randn(3, 8, 30), frames)
    x = seen[0]
    v = (frames.float() - 127.5) / 127.5
    assert torch.equal(x, v.permute(0, 1, 4, 2, 3).reshape(3, 24, 24, 32))  # the declared NCHW stacking
    assert torch.equal(x[1, 3 * 5 + 2], v[1, 5, :, :, 2])  # step 5's blue plane
    assert x.is_contiguous(memory_format=torch.channels_last)


def test_state_features_are_rotation_velocity_rates_without_position():
    s = np.concatenate([[5.0, -3.0, 2.0], quat_from_yaw(np.pi / 2), [1.0, 2.0, 3.0], [0.1, 0.2, 0.3]])
    r = s.copy()
    r[:3] = [100.0, 100.0, 100.0]
    f = state_features(s, r)
    assert f.shape == (30,) and f.dtype == np.float32
    # Yaw +90°: body x points along world y. R row-major = [[0,-1,0],[1,0,0],[0,0,1]].
    np.testing.assert_allclose(f[:9], [0, -1, 0, 1, 0, 0, 0, 0, 1], atol=1e-7)
    np.testing.assert_allclose(f[9:15], [1, 2, 3, 0.1, 0.2, 0.3], atol=1e-7)
    np.testing.assert_array_equal(f[:15], f[15:])  # positions differ, features do not: none are used


def test_history_rule_at_the_start_of_a_flight():
    np.testing.assert_array_equal(window_indices(0, 4), [0, 0, 0, 0])
    np.testing.assert_array_equal(window_indices(2, 4), [0, 0, 1, 2])
    np.testing.assert_array_equal(window_indices(9, 4), [6, 7, 8, 9])
    h = History(4)
    for k in range(6):
        h.push({"x": np.array([k])})
        expect = np.maximum(np.arange(k - 3, k + 1), 0)
        np.testing.assert_array_equal(h.window()["x"][:, 0], expect)


def test_oracle_position_input_online_and_offline(tmp_path):
    """position_input adds p - p_ref (world m) to the state features, online and in DAgger's data."""
    s = np.concatenate([[5.0, -3.0, 2.0], quat_from_yaw(0.3), [1.0, 2.0, 3.0], [0.1, 0.2, 0.3]])
    r = s.copy()
    r[:3] = [4.5, -3.0, 2.25]
    f = state_features(s, r, position=True)
    assert f.shape == (33,)
    np.testing.assert_allclose(f[30:], [0.5, 0.0, -0.25], atol=1e-7)
    np.testing.assert_array_equal(f[:30], state_features(s, r))
    with pytest.raises(ConfigError, match="position_input"):
        DDAConfig(branch="none", position_input="yes").validate()
    track = load_track("flat")
    lap = load_lap("worlds/laps/flat/test_00.csv", track)
    with World(track, WorldConfig()) as world:
        ctrl = DDAController(DDANet(DDAConfig(branch="none", position_input=True)))
        seen = []
        act = ctrl.act

        def spy(obs):
            cmd = act(obs)
            seen.append(ctrl.last_inputs["state"][-1].copy())
            return cmd

        ctrl.act = spy
        ep = rollout(world, ctrl, lap, config=RolloutConfig(duration=0.4, record_hz=25.0, camera_hz=None),
                     mixer=lambda t, pc, ec, obs: (np.array([9.81, 0, 0, 0]), False), rng=np.random.default_rng(0))
    err = ep.state[:, :3] - ep.reference[:, :3]
    np.testing.assert_allclose(np.array(seen)[:, 30:], err, atol=1e-6)
    assert np.abs(err[-1]).max() > 0.05  # hovering while the reference flies on: a real error to see
    data = DaggerData("none", 8, position=True)
    ep.label_fresh[:] = True
    ep.solve_ok[:] = True
    ep.expert_command[:] = 0.0
    data.add_episode(ep)
    state, _, _ = data.batch(np.arange(len(ep.t)))
    np.testing.assert_allclose(state[:, -1, 30:].numpy(), err, atol=1e-6)


def test_online_and_offline_windows_are_the_same(tmp_path):
    """Fly a (untrained) tracks controller; rebuild every tick's window from the episode."""
    track = load_track("flat")
    lap = load_lap("worlds/laps/flat/test_00.csv", track)
    with World(track, WorldConfig(camera=CameraConfig(width=160, height=120))) as world:
        net = DDANet(DDAConfig(branch="tracks"))
        ctrl = DDAController(net, TracksFrontEnd(world.camera.K))
        windows = []
        act = ctrl.act

        def spy(obs):
            cmd = act(obs)
            windows.append({k: v.copy() for k, v in ctrl.last_inputs.items()})
            return cmd

        ctrl.act = spy
        ep = rollout(world, ctrl, lap, expert=None, config=RolloutConfig(duration=1.0, record_hz=25.0, camera_hz=10.0),
                     mixer=lambda t, pc, ec, obs: (np.array([9.81, 0, 0, 0]), False), rng=np.random.default_rng(3))
    assert len(windows) == 26 == len(ep.t)
    data = DaggerData("tracks", 8)
    ep.label_fresh[:] = True
    ep.solve_ok[:] = True
    ep.expert_command[:] = 0.0
    data.add_episode(ep)
    state, visual, _ = data.batch(np.arange(len(ep.t)))
    assert isinstance(visual, FrameWindows)
    assert len(visual.frames) == len(np.unique(np.maximum(ep.frame_index(ep.t), 0)))  # each frame once
    for k, w in enumerate(windows):
        np.testing.assert_array_equal(state[k].numpy(), w["state"])
        np.testing.assert_array_equal(visual.full()[k].numpy(), w["visual"])
    # At the first tick the window is the first step, eight times.
    np.testing.assert_array_equal(windows[0]["state"], np.repeat(windows[0]["state"][-1:], 8, axis=0))


@pytest.mark.parametrize("branch", BRANCHES)
def test_checkpoint_round_trip(branch, tmp_path, attention_ckpt):
    torch.manual_seed(4)
    net = DDANet(DDAConfig(branch=branch, image_size=(24, 32)))
    net.state_mean.fill_(0.3)  # normalisation travels with the weights
    att = attention_ckpt if branch == "attention" else None
    path = save_controller(tmp_path / "c.pt", controller_checkpoint(net, att, {"note": "test"}))
    ctrl = load_controller(path, camera_K=np.eye(3))
    assert ctrl.config == net.config and ctrl.checkpoint_info == {"note": "test"}
    assert (ctrl.front_end is None) == (branch == "none")
    gen = torch.Generator().manual_seed(5)
    state, vis = torch.randn(2, 8, 30, generator=gen), _visual(branch, 2, 8, gen)
    torch.testing.assert_close(ctrl.net.command(state, vis), net.eval().command(state, vis))


def test_the_attention_encoders_runtime_travels_with_the_controller(tmp_path, attention_ckpt):
    """A controller trained with an encoder runtime flies with it (8 bits is opt-in); bad values are named."""
    path = save_controller(tmp_path / "c.pt", controller_checkpoint(
        DDANet(DDAConfig(branch="attention", attention_runtime="torch")), attention_ckpt))
    ctrl = load_controller(path)
    assert ctrl.config.attention_runtime == "torch" and ctrl.front_end.encoder.runtime == "torch"
    default = load_controller(save_controller(tmp_path / "d.pt", controller_checkpoint(
        DDANet(DDAConfig(branch="attention")), attention_ckpt)))
    assert default.config.attention_runtime == "auto"
    with pytest.raises(ConfigError, match="attention_runtime.*onnxruntime-int8"):
        DDAConfig(branch="attention", attention_runtime="int4").validate()


def test_bad_checkpoints_are_refused_by_name(tmp_path, attention_ckpt):
    good = controller_checkpoint(DDANet(DDAConfig(branch="attention")), attention_ckpt)
    cases = {
        "missing.pt": None,
        "empty.pt": b"",
        "random.pt": np.random.default_rng(0).bytes(4096),
        "text.pt": b"not a checkpoint\n",
        "foreign.pt": {"a": 1},
        "attention.pt": attention_ckpt,
        "no_config.pt": {k: v for k, v in good.items() if k != "config"},
        "bad_branch.pt": {**good, "config": {**good["config"], "branch": "lidar"}},
        "no_attention.pt": {**good, "attention": None},
        "tampered.pt": {**good, "attention": {**good["attention"], "state_dict": {
            k: v + 1 for k, v in good["attention"]["state_dict"].items()}}},
        "wrong_shapes.pt": {**good, "config": {**good["config"], "history": 4}},
        "stale_checksum.pt": {**good, "info": {"note": "edited after saving"}},
    }
    for name in ("bad_branch.pt", "no_attention.pt", "tampered.pt", "wrong_shapes.pt"):  # consistent files:
        cases[name]["sha256"] = controller_sha256(cases[name])  # what refuses them is the check under test
    messages = {
        "missing.pt": "no such file", "empty.pt": "expected a controller checkpoint .pt; the file is empty",
        "random.pt": "it is not a torch file", "text.pt": "it is not a torch file",
        "foreign.pt": "kind is None", "attention.pt": "kind is 'attention_net'.*attention checkpoint",
        "no_config.pt": "lacks the 'config' field", "bad_branch.pt": "config.branch",
        "no_attention.pt": "without its attention network", "tampered.pt": "does not match attention_sha256",
        "wrong_shapes.pt": "weights do not fit", "stale_checksum.pt": "damaged file: the checkpoint's content",
    }
    for name, content in cases.items():
        p = tmp_path / name
        if isinstance(content, bytes):
            p.write_bytes(content)
        elif content is not None:
            torch.save(content, p)
        with pytest.raises(CheckpointError, match=messages[name]) as e:
            load_controller(p, camera_K=np.eye(3))
        assert str(p) in str(e.value), name
    data = (tmp_path / "c.pt")
    torch.save(good, data)
    raw = data.read_bytes()
    data.write_bytes(raw[: len(raw) // 2])
    with pytest.raises(CheckpointError, match="c.pt: expected a controller checkpoint .pt; it is not a torch file"):
        load_controller(data)


def test_runs_recorded_before_the_encoder_runtime_existed_still_resume(tmp_path):
    """A DAgger folder and a study stage recorded without ``net.attention_runtime`` match its default."""
    import json

    from bulletrace.evaluation.protocol import settings_of
    from bulletrace.learning.dagger import _check_config
    from bulletrace.learning.dagger_config import preset_config

    cfg = preset_config("tiny", "attention", attention="a.pt")
    assert "attention_runtime" not in settings_of(cfg)["net"]  # a study stage's hash is what it was
    assert settings_of(preset_config("tiny", "attention", attention="a.pt", net={
        "attention_runtime": "onnxruntime-int8"}))["net"]["attention_runtime"] == "onnxruntime-int8"
    _check_config(tmp_path, cfg)
    recorded = json.loads((tmp_path / "config.json").read_text())
    assert "attention_runtime" not in recorded["net"]
    _check_config(tmp_path, cfg)  # the same run resumes
    with pytest.raises(ValueError, match="net"):
        _check_config(tmp_path, preset_config("tiny", "attention", attention="a.pt",
                                              net={"attention_runtime": "onnxruntime-int8"}))
