"""DAgger: the mixer, the schedule, labels for the visited state, a tiny run, resume after kill -9,
and the evaluation and fly.py on the tiny run's controller."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from bulletrace.config import ConfigError
from bulletrace.control.mpc import MPCConfig, MPCExpert
from bulletrace.evaluation.protocol import wilson_interval
from bulletrace.flights.policy_flights import DaggerMixer, flight_start
from bulletrace.flights.rollout import RolloutConfig, rollout
from bulletrace.learning.dagger import train_dagger
from bulletrace.learning.dagger_config import preset_config
from bulletrace.sim.track import load_track
from bulletrace.sim.world import World, WorldConfig
from bulletrace.trajectory import load_lap

ROOT = Path(__file__).resolve().parent.parent
U_MIN, U_MAX = np.array([0.5, -6, -6, -6.0]), np.array([21.7, 6, 6, 6.0])


def _mixer(threshold=1.0, noise_p=0.0, t_network=1.0, seed=0):
    return DaggerMixer(t_network, threshold, noise_p, np.array([6.0, 3.5, 3.5, 3.5]), np.random.default_rng(seed),
                       U_MIN, U_MAX)


def test_mixer_executes_the_network_exactly_within_the_threshold():
    m = _mixer(threshold=1.0)
    expert = np.array([10.0, 0.5, -0.5, 1.0])
    # Before t_network the expert flies, whatever the network says.
    cmd, by_expert = m(0.5, expert + 0.1, expert)
    assert by_expert and np.array_equal(cmd, expert)
    for delta, network_acts in [([0.9, 0.9, -0.9, 0.9], True), ([0.999, 0, 0, 0], True),
                                ([1.0, 0, 0, 0], False), ([0, 0, 0, -1.2], False), ([0, 1.5, 0, 0], False)]:
        policy = expert + np.array(delta)
        cmd, by_expert = m(2.0, policy, expert)
        assert by_expert == (not network_acts), delta
        np.testing.assert_array_equal(cmd, policy if network_acts else expert)
    # Without an expert the policy's command passes through.
    cmd, by_expert = m(2.0, expert, None)
    assert not by_expert and np.array_equal(cmd, expert)


def test_mixer_in_a_flight_with_commands_that_differ():
    class Const:
        rate_hz = 25.0

        def __init__(self, cmd):
            self.cmd = np.array(cmd, dtype=float)

        def reset(self):
            pass

        def act(self, obs):
            return self.cmd

    tr = load_track("flat")
    tr.spec.scenery.props = 0
    with World(tr, WorldConfig(camera=None)) as world:
        for gap, network_acts in ((0.5, True), (1.5, False)):
            pol, exp = Const([9.81, 0, 0, gap]), Const([9.81, 0, 0, 0])
            ep = rollout(world, pol, expert=exp, mixer=_mixer(1.0, t_network=0.4),
                         config=RolloutConfig(duration=1.0, record_hz=25.0, camera_hz=None))
            late = ep.t >= 0.4 - 1e-9  # the network may act from t_network on
            assert (~ep.expert_acting[late]).all() == network_acts
            np.testing.assert_allclose(ep.command[late, 3], gap if network_acts else 0.0)
            assert ep.expert_acting[~late].all()


def test_mixer_position_takeover_and_release():
    """With ``takeover_m`` the expert flies from an error above it until the error is below ``release_m``."""
    from bulletrace.types import Observation

    class Ref:  # the reference sits at the origin at every time
        def sample(self, t):
            return SimpleNamespace(p=np.zeros((1, 3)), q=np.array([[1.0, 0, 0, 0]]), v=np.zeros((1, 3)),
                                   omega=np.zeros((1, 3)))

    m = DaggerMixer(1.0, 100.0, 0.0, np.array([6.0, 3.5, 3.5, 3.5]), np.random.default_rng(0), U_MIN, U_MAX,
                    takeover_m=0.5, release_m=0.2)
    expert, policy = np.array([10.0, 0, 0, 0]), np.array([12.0, 1, 0, 0])

    def tick(x):
        state = np.zeros(13)
        state[0], state[3] = x, 1.0
        return m(2.0, policy, expert, Observation(2.0, state, Ref()))[1]

    # error (m) along a drift out and back, and who flies: the network, the expert from > 0.5 m,
    # still the expert between 0.5 and 0.2 m on the way back, the network again below 0.2 m.
    path = [(0.1, False), (0.49, False), (0.51, True), (0.8, True), (0.4, True), (0.21, True), (0.19, False),
            (0.45, False), (-0.6, True)]
    assert [tick(x) for x, _ in path] == [who for _, who in path]
    assert m.takeovers == 2
    with pytest.raises(ValueError, match="observation"):
        m(2.0, policy, expert)


def test_noise_schedule_and_draws():
    cfg = preset_config("cpu", "none")
    assert [cfg.round_noise_p(r) for r in range(5)] == pytest.approx([0.05, 0.1, 0.2, 0.3, 0.3])
    assert [cfg.round_threshold(r) for r in range(4)] == pytest.approx([1.0, 1.5, 2.0, 2.5])
    assert cfg.takeover_m == 0.0  # the paper's rule: no position takeover
    m = _mixer(threshold=100.0, noise_p=0.2, seed=3)
    expert = np.array([10.0, 0.0, 0.0, 0.0])
    out = [m(2.0, expert + 0.01, expert) for _ in range(20000)]
    noisy = np.array([e for _, e in out])
    # Noisy ticks: binomial(20000, 0.2), 5 sigma = ±283.
    assert abs(noisy.sum() - 4000) < 283 and m.noisy_ticks == noisy.sum()
    d = np.array([c for c, e in out if e]) - expert
    assert (np.abs(d[:, 0]) <= 6.0 + 1e-12).all() and (np.abs(d[:, 1:]) <= 3.5 + 1e-12).all()
    assert d[:, 0].max() > 5.0 and d[:, 0].min() < -5.0 and d[:, 3].max() > 3.0  # the full ± range is used
    assert np.std(d[:, 2]) == pytest.approx(3.5 / np.sqrt(3), rel=0.05)  # uniform on ±3.5


def test_labels_are_solved_for_the_visited_state():
    """The network (here: a constant command) flies; the labels are the expert's for where it went."""
    track = load_track("flat")
    lap = load_lap(ROOT / "worlds/laps/flat/train_04.csv", track)

    class Drifter:
        rate_hz = 25.0

        def reset(self):
            pass

        def act(self, obs):
            return np.array([9.5, 0.1, 0.0, 0.0])  # rolls away from the reference

    with World(track, WorldConfig(camera=None)) as world:
        expert = MPCExpert(MPCConfig(rate_hz=25.0, sqp_iterations=10))  # DaggerConfig.label_iterations
        t0, x0 = flight_start(lap, 0.4, 0.0, 0.0, np.random.default_rng(0))
        ep = rollout(world, Drifter(), lap, expert=expert, initial_state=x0, t0=t0, mixer=_mixer(50.0, 0.0, lap.t0),
                     config=RolloutConfig(duration=1.2, record_hz=25.0, camera_hz=None))
        flown_by_expert = rollout(world, expert, lap, expert=expert, initial_state=x0, t0=t0,
                                  config=RolloutConfig(duration=1.2, record_hz=25.0, camera_hz=None))
    late = (ep.t > lap.t0 + 0.3) & ep.label_fresh
    assert ep.label_fresh[:-1].all() and ep.solve_ok[ep.label_fresh].all()
    assert ep.position_error()[late].max() > 0.3  # it did drift
    # Labels differ from the expert's own flight at the same times ...
    n = min(len(ep.t), len(flown_by_expert.t))
    assert np.abs(ep.expert_command[:n][late[:n]] - flown_by_expert.expert_command[:n][late[:n]]).max() > 0.5
    # ... and agree with a cold solve iterated to convergence from the visited state: the problem
    # is not convex (saturated rates), so most, not all, ticks land on the same solution.
    cold = MPCExpert(MPCConfig(rate_hz=25.0, init_iterations=50, sqp_tol=1e-6))
    diffs = []
    for k in np.flatnonzero(late):
        cold.reset()
        diffs.append(np.abs(ep.expert_command[k] - cold(float(ep.t[k]), ep.state[k], lap).command).max())
    assert np.median(diffs) < 0.2 and np.mean(np.array(diffs) < 0.6) >= 0.75, np.round(diffs, 3)


def test_config_validation_names_the_field():
    with pytest.raises(ConfigError, match="epochs"):
        preset_config("tiny", "none", rollouts=[2, 2], epochs=[1])
    with pytest.raises(ConfigError, match="attention"):
        preset_config("tiny", "attention")
    with pytest.raises(ConfigError, match="noise_p"):
        preset_config("tiny", "none", noise_p=1.5)
    with pytest.raises(ConfigError, match="train_precision.*one of float32, bfloat16"):
        preset_config("tiny", "none", train_precision="float16")
    with pytest.raises(ValueError, match="unknown preset"):
        preset_config("huge", "none")


def test_wilson_interval():
    # Wilson (z = 1.96): 8/10 -> [0.490, 0.943] (Newcombe 1998, Table I style values), 0/10 -> [0, 0.278].
    lo, hi = wilson_interval(8, 10)
    assert lo == pytest.approx(0.4902, abs=1e-3) and hi == pytest.approx(0.9433, abs=1e-3)
    lo, hi = wilson_interval(0, 10)
    assert lo == 0.0 and hi == pytest.approx(0.2775, abs=1e-3)
    assert np.isnan(wilson_interval(0, 0)[0])
    for n in range(1, 200):  # the ends are exact, so a rate never lies outside its own interval
        assert wilson_interval(n, n)[1] == 1.0 and wilson_interval(0, n)[0] == 0.0


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("dagger") / "tracks"
    cfg = preset_config("tiny", "tracks")
    log = train_dagger(cfg, out, workers=1, progress=False)
    return out, log


def test_tiny_dagger_end_to_end(tiny_run):
    out, log = tiny_run
    (r,) = log["rounds"]
    assert r["rollouts"] == 2 and r["samples_train"] > 100 and np.isfinite(r["train_loss"])
    assert r["network_share"] == 0.0  # round 0: the untrained network never comes within the threshold
    for name in ("latest.pt", "round_0.pt", "init.pt", "log.json", "log.png", "config.json", "train_state.pt"):
        assert (out / name).exists(), name
    index = json.loads((out / "flights" / "index.json").read_text())
    assert sorted(index) == ["r0_000", "r0_001"] and all(v["used"] for v in index.values())
    from bulletrace.dataset import read_episode

    ep, _ = read_episode(out / "flights" / "r0_000.h5")
    assert ep.frames is None and ep.front_end["tracks"].shape[1:] == (40, 5)  # front-end outputs, not frames
    assert ep.label_fresh[:-1].all() and np.allclose(np.diff(ep.t[:-1]), 0.04)
    # The same folder with other settings is refused, saying what differs.
    with pytest.raises(ValueError, match="a DAgger run with other settings.*seed: 0 -> 5"):
        train_dagger(preset_config("tiny", "tracks", seed=5), out, progress=False)
    # A finished run resumed does nothing new.
    again = train_dagger(preset_config("tiny", "tracks"), out, progress=False)
    assert len(again["rounds"]) == 1


def test_dagger_killed_mid_round_resumes(tmp_path):
    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "bulletrace", "train-controller", "--branch", "none", "--preset", "tiny",
           "--workers", "1", "--out", str(out)]
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=env, cwd=ROOT)
    try:
        while proc.poll() is None and not (out / "flights" / "r0_000.h5").exists():
            time.sleep(0.01)
        proc.send_signal(signal.SIGKILL)  # during the second flight of round 0
    finally:
        proc.kill()
        proc.wait()
    assert proc.returncode == -signal.SIGKILL, proc.stderr.read().decode()[-2000:]
    first = out / "flights" / "r0_000.h5"
    assert first.exists() and not (out / "latest.pt").exists()
    mtime = first.stat().st_mtime_ns
    done = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=ROOT)
    assert done.returncode == 0, done.stderr[-2000:]
    log = json.loads((out / "log.json").read_text())
    assert len(log["rounds"]) == 1 and log["rounds"][0]["rollouts"] == 2
    assert first.stat().st_mtime_ns == mtime  # the finished flight was kept, not flown again
    assert (out / "latest.pt").exists()


def test_fly_tool_on_the_tiny_controller(tiny_run, tmp_path):
    out, _ = tiny_run
    res = subprocess.run([sys.executable, "-m", "bulletrace", "fly", "--ckpt", str(out / "latest.pt"),
                          "--laps", "test_03", "--workers", "1", "--width", "160", "--height", "120",
                          "--camera-hz", "10", "--out", str(tmp_path / "fly")], capture_output=True, text=True,
                         cwd=ROOT)
    assert res.returncode == 0, res.stderr[-2000:]
    assert "test_03_r00" in res.stdout and "95 % Wilson" in res.stdout
    results = json.loads((tmp_path / "fly" / "results.json").read_text())
    (row,) = results["flights"]
    assert row["gates_before_network"] == 0 and 0 <= row["gates"] <= 10
    assert results["summary"]["test"]["flights"] == 1
    for f in ("fpv.mp4", "top_down.png"):
        assert (tmp_path / "fly" / f).stat().st_size > 1000, f
    # The same folder with other settings is refused, naming what differs.
    again = subprocess.run([sys.executable, "-m", "bulletrace", "fly", "--ckpt", str(out / "latest.pt"),
                            "--laps", "test_03", "--reps", "2", "--workers", "1", "--width", "160", "--height", "120",
                            "--camera-hz", "10", "--out", str(tmp_path / "fly")], capture_output=True, text=True,
                           cwd=ROOT)
    assert again.returncode == 2 and "holds an evaluation with other settings" in again.stderr, again.stderr
    assert "'repetitions': 1" in again.stderr
    # A user's mistakes: one line, exit 2, nothing left behind.
    for args, msg in ((["--ckpt", str(tmp_path / "nope.pt")], "no such file"),
                      (["--ckpt", str(ROOT / "README.md")], "controller checkpoint .pt; it is not a torch file"),
                      (["--ckpt", "expert", "--reps", "0"], "--reps: expected an integer in [1, 1000]")):
        bad = subprocess.run([sys.executable, "-m", "bulletrace", "fly", *args, "--out", str(tmp_path / "bad")],
                             capture_output=True, text=True, cwd=ROOT)
        assert bad.returncode == 2 and msg in bad.stderr and "Traceback" not in bad.stderr, (args, bad.stderr)
        assert len(bad.stderr.strip().splitlines()) == 1
        assert not (tmp_path / "bad").exists()


def test_side_by_side_holds_the_shorter_video_dimmed():
    from bulletrace.evaluation.versus import side_by_side

    left = [np.full((4, 6, 3), 200, np.uint8)] * 3
    right = [np.full((5, 2, 3), 100, np.uint8)] * 5
    out = side_by_side(left, right, gap=1)
    assert len(out) == 5 and out[0].shape == (5, 6 + 1 + 2, 3)
    assert out[0][0, 0, 0] == 200 and out[4][0, 0, 0] == 100 and out[4][0, 8, 0] == 100
    assert out[0][4, 0, 0] == 0 and out[0][0, 6, 0] == 0  # padding below the shorter frame, the gap
    with pytest.raises(ValueError):
        side_by_side([], right)


def test_versus_demo_on_the_tiny_controller(tiny_run, tmp_path):
    """The demo flies the controller and the expert on one lap and shows both."""
    import cv2

    from bulletrace.evaluation.versus import run_versus, versus_table

    out, _ = tiny_run
    s = run_versus(str(out / "latest.pt"), tmp_path / "demo", lap="test_03", width=160, height=120,
                   camera_hz=10.0, progress=False)
    (ctrl, expert) = s["flights"]
    assert expert["who"] == "MPC expert" and expert["gates"] == "10/10" and expert["collision"] == "none"
    assert 9.0 < expert["lap_time_s"] < 16.0 and ctrl["who"] == "latest controller"
    cap = cv2.VideoCapture(s["files"]["video"])
    # 160-px frames are shown enlarged ×2 (controller_overlay) so the HUD fits
    assert int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)) == 2 * 320 + 4 and int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) >= 90
    assert (tmp_path / "demo" / "top_down.png").stat().st_size > 1000
    assert "MPC expert" in versus_table(s)
    assert json.loads((tmp_path / "demo" / "summary.json").read_text())["lap"] == "test_03"


def test_flight_start_outside_the_arena_is_a_clear_error():
    from bulletrace.flights.policy_flights import flight_start
    from bulletrace.sim.track import ArenaSpec

    track = load_track("flat")
    lap = load_lap(ROOT / "worlds/laps/flat/test_00.csv", track)
    t0, x0 = flight_start(lap, 0.5, 0.0, 0.0, np.random.default_rng(0), track.arena)
    assert t0 == pytest.approx(lap.t0 - 0.5) and track.arena.contains(x0.p)
    small = ArenaSpec(x=(-2.0, 2.0), y=(-2.0, 2.0), z=(0.0, 8.0))
    with pytest.raises(ValueError, match=r"start 0.5 s before the lap .* outside the arena x \[-2.0, 2.0\]"):
        flight_start(lap, 0.5, 0.0, 0.0, np.random.default_rng(0), small)


@pytest.mark.unit
@pytest.mark.parametrize("branch", ["tracks", "attention", "none", "image"])
def test_daggers_training_step_is_the_declared_networks_step(branch):
    """DAgger's step (matrix-product convolutions, PointNet's last layer after the mean, each distinct
    frame of a batch once, fused Adam) trains the same network as the modules applied as declared
    with plain Adam: losses and weights agree after a few steps (dropout off so both draw nothing).

    In float64 (the visual inputs stay float32, as the network reads them): in float32 the two forms
    round differently, and Adam moves a weight by about its learning rate whatever the size of its
    gradient, as long as that is well above Adam's eps (1e-8), so a gradient near zero rounded to the
    other sign moves that weight the other way (on an AVX2 host, 0.7 % of the image branch's first
    weights ended 4.5e-4 apart after 3 steps). Float64's rounding (~1e-16) lies far below eps: the
    weights agree within ~1e-15 (measured). The float32 kernels of the fast form are checked against
    the spelled-out windows, value and gradient, in tests/test_dda.py.
    """
    import torch

    from bulletrace.bench.training import as_declared, random_batch, spelled_out
    from bulletrace.control.dda import DDANet
    from bulletrace.learning.training import make_optimizer, train_step

    def float64(batch):
        state, visual, label = batch
        return state.double(), visual, label.double()

    cfg = preset_config("cpu", branch, attention="models/attention_net.pt", net={"visual_dropout": 0.0,
                                                                                "image_size": [24, 32]})
    nets, opts = [], []
    for reference in (False, True):
        torch.manual_seed(0)
        net = DDANet(cfg.net).double()
        nets.append(as_declared(net) if reference else net)
        opts.append(torch.optim.Adam(net.parameters(), lr=cfg.lr) if reference else make_optimizer(net, cfg.lr))
    start = [p.detach().clone() for p in nets[0].parameters()]
    rng = np.random.default_rng(1)
    for _ in range(3):
        batch = float64(random_batch(branch, 8, cfg.net.history, (24, 32), cfg.net.attention_dim, rng))
        fast, ref = (train_step(n, o, *b, cfg.grad_clip) for n, o, b in zip(nets, opts, (batch, spelled_out(batch))))
        assert fast == pytest.approx(ref, rel=1e-10)
    for (name, a), b in zip(nets[0].named_parameters(), nets[1].parameters()):
        assert a.dtype == torch.float64 and torch.allclose(a, b, atol=1e-10, rtol=1e-8), name
    assert all(not torch.equal(a, b) for a, b in zip(nets[0].parameters(), start))  # every weight moved


@pytest.mark.unit
def test_bfloat16_training_step_runs_the_image_front_in_bfloat16_and_the_rest_in_float32():
    """``train_precision: bfloat16``: the image branch's first two convolutions compute in
    bfloat16, the later ones in float32 (their outputs' dtypes), weights and Adam's state stay
    float32; at the preset's 30x40 frames, over repeated calls (oneDNN's bfloat16 weight gradient
    on the last convolution's 1x1 map returns garbage from the third call or so), the loss and
    gradients match float32's within bfloat16's rounding (8 bits of mantissa; measured ~1e-5 on
    the loss, ~1 % on the gradients; stated 1 % and 5 %). Other branches refuse bfloat16.
    """
    import torch

    from bulletrace.bench.training import random_batch
    from bulletrace.control.dda import DDANet
    from bulletrace.learning.training import make_optimizer, train_step

    cfg = preset_config("cpu", "image", net={"visual_dropout": 0.0})
    assert list(cfg.net.image_size) == [30, 40]
    batch = random_batch("image", 16, cfg.net.history, (30, 40), cfg.net.attention_dim, np.random.default_rng(2))
    for step in range(4):
        dtypes: list[torch.dtype] = []
        losses, grads = [], []
        for precision in ("float32", "bfloat16"):
            torch.manual_seed(0)
            net = DDANet(cfg.net)
            opt = make_optimizer(net, 1e-3)
            hooks = [m.register_forward_hook(lambda m, i, o, seen=dtypes: seen.append(o.dtype))
                     for m in net.modules() if isinstance(m, torch.nn.Conv2d)]
            losses.append(train_step(net, opt, *batch, cfg.grad_clip, precision))
            for h in hooks:
                h.remove()
            assert all(p.dtype == torch.float32 for p in net.parameters())
            assert all(v.dtype == torch.float32 for st in opt.state.values() for v in st.values()
                       if v.is_floating_point())
            grads.append(torch.cat([p.grad.flatten() for p in net.parameters()]))  # the step's, clipped
        f32, bf16 = torch.float32, torch.bfloat16
        assert dtypes == [f32] * 5 + [bf16, bf16, f32, f32, f32], step
        assert losses[1] == pytest.approx(losses[0], rel=1e-2), step
        assert float(torch.linalg.norm(grads[1] - grads[0]) / torch.linalg.norm(grads[0])) < 0.05, step
    with pytest.raises(ValueError, match="precision: expected one of float32, bfloat16"):
        train_step(net, opt, *batch, cfg.grad_clip, "float16")
    with pytest.raises(ConfigError, match="train_precision.*image branch only"):
        preset_config("tiny", "tracks", train_precision="bfloat16")
    blind = DDANet(preset_config("cpu", "none").net)
    with pytest.raises(ValueError, match="only for the image branch"):
        blind(torch.zeros(1, cfg.net.history, 30), None, "bfloat16")


@pytest.mark.unit
def test_validation_rows_are_a_fixed_subset_per_round():
    from bulletrace.learning.training import validation_rows

    val = np.arange(100, 400, 3)  # 100 validation rows
    sub = validation_rows(val, 30, seed=5, r=2)
    assert len(sub) == 30 and len(np.unique(sub)) == 30 and np.isin(sub, val).all()
    assert np.all(np.diff(sub) > 0)  # in val's order
    np.testing.assert_array_equal(sub, validation_rows(val, 30, seed=5, r=2))  # a resumed run: the same rows
    assert not np.array_equal(sub, validation_rows(val, 30, seed=5, r=3))  # another round: others
    assert validation_rows(val, 0, 5, 2) is val and validation_rows(val, 100, 5, 2) is val  # all


def test_epochs_before_the_last_validate_on_a_subset_and_train_the_same_weights(tmp_path):
    """``val_samples_per_epoch``: the epochs before a round's last score that many validation
    samples, the last every one (the round's loss); the weights are the same as with every sample
    scored each epoch (validation draws nothing and changes nothing; stated within 1e-6, relative,
    for the same ops on the same machine).
    """
    import torch

    from bulletrace.control.dda import DDANet
    from bulletrace.learning.dagger_data import DaggerData
    from bulletrace.learning.training import train_epochs

    track = load_track("flat")
    lap = load_lap(ROOT / "worlds/laps/flat/train_00.csv", track)
    with World(track, WorldConfig(camera=None)) as world:
        expert = MPCExpert(MPCConfig(rate_hz=25.0, sqp_iterations=3))
        ep = rollout(world, expert, lap, expert=expert,
                     config=RolloutConfig(duration=2.0, record_hz=25.0, camera_hz=None))
    data = DaggerData("none", 8)
    data.add_episode(ep, split="train", name="a")
    data.add_episode(ep, split="val", name="b")
    n_val = len(data.samples(split="val"))
    assert n_val > 20
    results = []
    for n in (0, 20):
        cfg = preset_config("tiny", "none", epochs=[3], val_samples_per_epoch=n)
        torch.manual_seed(0)
        net = DDANet(cfg.net)
        net.fit_normalisation(*data.normalisation_arrays())
        log = train_epochs(net, data, cfg, 0, tmp_path / f"state_{n}.pt", progress=False)
        results.append((log, [p.detach().clone() for p in net.parameters()]))
    (full, w_full), (sub, w_sub) = results
    assert [e["val_samples"] for e in full["epochs"]] == [n_val] * 3
    assert [e["val_samples"] for e in sub["epochs"]] == [20, 20, n_val]
    assert sub["val_loss"] == pytest.approx(full["val_loss"], rel=1e-6)  # the round's loss: every sample
    assert sub["epochs"][0]["val_loss"] != full["epochs"][0]["val_loss"]  # a subset's is not
    for a, b in zip(w_full, w_sub):
        torch.testing.assert_close(a, b, rtol=1e-6, atol=1e-8)
    with pytest.raises(ConfigError, match="val_samples_per_epoch"):
        preset_config("tiny", "none", val_samples_per_epoch=-1)


@pytest.mark.unit
def test_study_stages_recorded_before_precision_and_validation_subset_still_match():
    """``ADDED_DAGGER_DEFAULTS`` are DaggerConfig's defaults, left out of a stage's settings at
    them (so an older study's hash holds) and kept when changed."""
    from bulletrace.evaluation.protocol import settings_of
    from bulletrace.learning.dagger_config import ADDED_DAGGER_DEFAULTS, DaggerConfig

    defaults = DaggerConfig()
    assert all(getattr(defaults, k) == v for k, v in ADDED_DAGGER_DEFAULTS.items())
    assert not set(ADDED_DAGGER_DEFAULTS) & set(settings_of(preset_config("tiny", "image")))
    changed = settings_of(preset_config("tiny", "image", train_precision="bfloat16", val_samples_per_epoch=0))
    assert changed["train_precision"] == "bfloat16" and changed["val_samples_per_epoch"] == 0


def _flat(d: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in d.items():
        out.update(_flat(v, f"{prefix}{k}.") if isinstance(v, dict) else {prefix + k: v})
    return out


def test_the_cpu_fast_preset_is_cpu_with_each_camera_at_the_size_its_front_end_reads():
    """cpu-fast differs from cpu in exactly the cameras (tracks and attention 200×150, image 80×60)
    and the attention encoder's runtime; the schedule, the networks and the blind branch are cpu's."""
    from bulletrace.config import to_mapping

    expected = {"tracks": {"width": (400, 200), "height": (300, 150)},
                "attention": {"width": (400, 200), "height": (300, 150),
                              "net.attention_runtime": ("auto", "onnxruntime-int8")},
                "image": {"width": (400, 80), "height": (300, 60)}, "none": {}}
    for branch, diff in expected.items():
        cpu, fast = (_flat(to_mapping(preset_config(p, branch, attention="a.pt"))) for p in ("cpu", "cpu-fast"))
        assert cpu.keys() == fast.keys()
        assert {k: (cpu[k], fast[k]) for k in cpu if cpu[k] != fast[k]} == diff, branch
    assert preset_config("cpu-fast", "image").net.image_size == preset_config("cpu", "image").net.image_size
