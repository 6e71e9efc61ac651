"""Attention network: ResNet-18 layout, shapes, loss, checkpoints, dataset, training, evaluation."""

import hashlib

import h5py
import numpy as np
import pytest
import torch

from bulletrace.dataset import write_episode
from bulletrace.flights.rollout import Episode
from bulletrace.vision.attention.encoder import AttentionEncoder
from bulletrace.vision.attention.maps import attention_maps_for_frames, scale_gaze_px
from bulletrace.vision.attention.net import (
    AttentionNet,
    AttentionNetConfig,
    kl_loss,
    make_checkpoint,
    model_from_checkpoint,
    preprocess,
    weights_sha256,
)
from bulletrace.vision.attention.train import (
    AttentionDataset,
    AugmentConfig,
    TrainConfig,
    augment_batch,
    evaluate_attention,
    format_table,
    plot_examples,
    save_results,
    scan_episodes,
    split_train_val_laps,
    train_attention,
)
from bulletrace.vision.resnet import ResNet18, load_torchvision_state_dict


@pytest.fixture(autouse=True)
def one_thread():
    """One torch thread: on a shared 2-core machine a second (spinning) thread slows tiny ops ~5x."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


# --------------------------------------------------------------------------- torchvision layout

# torchvision.models.resnet18: conv weights and BN channel counts, written out by hand.
_CONVS = {
    "conv1.weight": (64, 3, 7, 7),
    "layer1.0.conv1.weight": (64, 64, 3, 3), "layer1.0.conv2.weight": (64, 64, 3, 3),
    "layer1.1.conv1.weight": (64, 64, 3, 3), "layer1.1.conv2.weight": (64, 64, 3, 3),
    "layer2.0.conv1.weight": (128, 64, 3, 3), "layer2.0.conv2.weight": (128, 128, 3, 3),
    "layer2.0.downsample.0.weight": (128, 64, 1, 1),
    "layer2.1.conv1.weight": (128, 128, 3, 3), "layer2.1.conv2.weight": (128, 128, 3, 3),
    "layer3.0.conv1.weight": (256, 128, 3, 3), "layer3.0.conv2.weight": (256, 256, 3, 3),
    "layer3.0.downsample.0.weight": (256, 128, 1, 1),
    "layer3.1.conv1.weight": (256, 256, 3, 3), "layer3.1.conv2.weight": (256, 256, 3, 3),
    "layer4.0.conv1.weight": (512, 256, 3, 3), "layer4.0.conv2.weight": (512, 512, 3, 3),
    "layer4.0.downsample.0.weight": (512, 256, 1, 1),
    "layer4.1.conv1.weight": (512, 512, 3, 3), "layer4.1.conv2.weight": (512, 512, 3, 3),
}
_BNS = {
    "bn1": 64,
    "layer1.0.bn1": 64, "layer1.0.bn2": 64, "layer1.1.bn1": 64, "layer1.1.bn2": 64,
    "layer2.0.bn1": 128, "layer2.0.bn2": 128, "layer2.0.downsample.1": 128, "layer2.1.bn1": 128, "layer2.1.bn2": 128,
    "layer3.0.bn1": 256, "layer3.0.bn2": 256, "layer3.0.downsample.1": 256, "layer3.1.bn1": 256, "layer3.1.bn2": 256,
    "layer4.0.bn1": 512, "layer4.0.bn2": 512, "layer4.0.downsample.1": 512, "layer4.1.bn1": 512, "layer4.1.bn2": 512,
}


def torchvision_like_state_dict(seed=0, num_batches_tracked=True):
    g = torch.Generator().manual_seed(seed)
    sd = {k: torch.randn(s, generator=g) for k, s in _CONVS.items()}
    for name, c in _BNS.items():
        sd[f"{name}.weight"] = torch.rand(c, generator=g) + 0.5
        sd[f"{name}.bias"] = torch.randn(c, generator=g)
        sd[f"{name}.running_mean"] = torch.randn(c, generator=g)
        sd[f"{name}.running_var"] = torch.rand(c, generator=g) + 0.5
        if num_batches_tracked:
            sd[f"{name}.num_batches_tracked"] = torch.tensor(12345, dtype=torch.long)
    sd["fc.weight"] = torch.randn(1000, 512, generator=g)
    sd["fc.bias"] = torch.randn(1000, generator=g)
    return sd


def test_torchvision_state_dict_loads_strictly(tmp_path):
    sd = torchvision_like_state_dict()
    assert len(sd) == 20 + 20 * 5 + 2 == 122  # 102 without the 20 num_batches_tracked
    torch.save(sd, tmp_path / "resnet18.pth")
    model = ResNet18()
    assert set(model.state_dict()) == set(sd)
    model.load_state_dict(torch.load(tmp_path / "resnet18.pth"))  # strict by default
    missing, unexpected = load_torchvision_state_dict(ResNet18(), tmp_path / "resnet18.pth")
    assert missing == [] and unexpected == []
    for k, v in model.state_dict().items():
        assert torch.equal(v, sd[k]), k
    # Files saved before PyTorch 0.4.1 have no num_batches_tracked: they load as in PyTorch.
    old = torchvision_like_state_dict(num_batches_tracked=False)
    assert len(old) == 102
    load_torchvision_state_dict(ResNet18(), old)


def test_wrong_state_dict_fails_with_the_keys_listed():
    sd = torchvision_like_state_dict()
    del sd["layer3.1.bn2.running_var"]
    sd["layer5.0.conv1.weight"] = torch.zeros(1)
    with pytest.raises(KeyError, match=r"layer3\.1\.bn2\.running_var.*layer5\.0\.conv1\.weight"):
        load_torchvision_state_dict(ResNet18(), sd)
    sd = torchvision_like_state_dict()
    sd["layer1.0.conv1.weight"] = torch.zeros(64, 64, 5, 5)
    with pytest.raises(ValueError, match=r"layer1\.0\.conv1\.weight"):
        load_torchvision_state_dict(ResNet18(), sd)


def test_pretrained_encoder_takes_the_first_two_stages():
    sd = torchvision_like_state_dict(seed=3)
    net = AttentionNet(AttentionNetConfig(input_size=(60, 80)))
    net.load_pretrained_encoder(sd)
    for k, v in net.encoder.state_dict().items():
        assert torch.equal(v, sd[k]), k


# --------------------------------------------------------------------------- network


def test_shapes_and_log_softmax():
    g = torch.Generator().manual_seed(0)
    net = AttentionNet(generator=g).eval()
    frames = np.random.default_rng(0).integers(0, 256, (2, 300, 400, 3), dtype=np.uint8)
    x = net.preprocess(frames)
    assert x.shape == (2, 3, 300, 400)
    with torch.no_grad():
        assert net.encode(x).shape == (2, 128, 38, 50)
        logp = net(x)
        assert logp.shape == (2, 1, 300, 400)
        np.testing.assert_allclose(logp.exp().sum(dim=(1, 2, 3)).numpy(), 1.0, atol=1e-5)
        assert net.features(x).shape == (2, 475)
    enc = AttentionEncoder(net)
    f = enc(frames)
    assert f.shape == (2, 475) and f.dtype == np.float32
    # The BN-folded inference trunk gives the same features as the plain encoder.
    with torch.no_grad():
        np.testing.assert_allclose(f, net.features(x).numpy(), rtol=1e-4, atol=1e-4)
    small = AttentionEncoder(AttentionNet(AttentionNetConfig(input_size=(120, 160)), generator=g))
    assert small(frames).shape == (2, 475)  # 300x400 frames resized to 120x160
    assert small(frames[0]).shape == (1, 475)
    assert small.predict_maps(frames).shape == (2, 120, 160)


def test_preprocess_accepts_uint8_and_float():
    rng = np.random.default_rng(1)
    u8 = rng.integers(0, 256, (3, 30, 40, 3), dtype=np.uint8)
    a = preprocess(u8, (30, 40))
    b = preprocess(torch.from_numpy(u8).permute(0, 3, 1, 2).float() / 255, (30, 40))
    torch.testing.assert_close(a, b)
    assert preprocess(u8, (15, 20)).shape == (3, 3, 15, 20)
    with pytest.raises(ValueError):
        preprocess(np.zeros((2, 3, 10, 10), np.uint8))


def blob_maps(centres, shape, sigma=4.0):
    h, w = shape
    v, u = np.mgrid[0:h, 0:w]
    maps = np.stack([np.exp(-((u - cu) ** 2 + (v - cv) ** 2) / (2 * sigma**2)) for cu, cv in centres])
    return torch.from_numpy((maps / maps.sum(axis=(1, 2), keepdims=True)).astype(np.float32))


def test_kl_loss_and_training_steps_lower_it():
    shape = (60, 80)
    target = blob_maps([(20, 15), (60, 40), (40, 30), (10, 50)], shape)
    assert float(kl_loss(target.log()[:, None], target)) == pytest.approx(0.0, abs=1e-5)
    uniform = torch.full((4, 1, *shape), -np.log(shape[0] * shape[1]))
    assert float(kl_loss(uniform, target)) > 1.0
    net = AttentionNet(AttentionNetConfig(input_size=shape), generator=torch.Generator().manual_seed(0)).train()
    x = torch.randn(4, 3, *shape, generator=torch.Generator().manual_seed(1))
    opt = torch.optim.Adam(net.parameters(), lr=1e-3)
    before = kl_loss(net(x), target).item()
    for _ in range(5):
        loss = kl_loss(net(x), target)
        opt.zero_grad()
        loss.backward()
        opt.step()
    after = kl_loss(net(x), target).item()
    assert after < before


def test_augmentation_is_photometric_and_seeded():
    x = torch.rand(6, 3, 40, 50, generator=torch.Generator().manual_seed(0))
    cfg = AugmentConfig(p=1.0)
    a = augment_batch(x, cfg, torch.Generator().manual_seed(5))
    b = augment_batch(x, cfg, torch.Generator().manual_seed(5))
    assert a.shape == x.shape and torch.equal(a, b)
    assert a.min() >= 0 and a.max() <= 1 and not torch.equal(a, x)
    assert torch.equal(augment_batch(x, AugmentConfig(p=0.0), torch.Generator().manual_seed(5)), x)


# --------------------------------------------------------------------------- checkpoints


def test_checkpoint_round_trip_is_exact(tmp_path):
    cfg = AttentionNetConfig(input_size=(60, 80))
    net = AttentionNet(cfg, generator=torch.Generator().manual_seed(2))
    # Make the BN statistics non-trivial so the round trip covers buffers.
    net.train()
    with torch.no_grad():
        net(torch.randn(2, 3, 60, 80, generator=torch.Generator().manual_seed(3)))
    torch.save(make_checkpoint(net, epoch=3), tmp_path / "c.pt")
    back = model_from_checkpoint(tmp_path / "c.pt")
    assert back.config == cfg
    for k, v in net.state_dict().items():
        assert torch.equal(v, back.state_dict()[k]), k
    frames = np.random.default_rng(0).integers(0, 256, (3, 300, 400, 3), dtype=np.uint8)
    loaded = AttentionEncoder.from_checkpoint(tmp_path / "c.pt")
    np.testing.assert_array_equal(AttentionEncoder(net)(frames), loaded(frames))


def test_encoder_rejects_wrong_checkpoints(tmp_path):
    net = AttentionNet(AttentionNetConfig(input_size=(60, 80)))
    good = make_checkpoint(net)
    no_kind = {k: v for k, v in good.items() if k != "kind"}
    torch.save(no_kind, tmp_path / "no_kind.pt")
    with pytest.raises(KeyError, match="kind"):
        AttentionEncoder.from_checkpoint(tmp_path / "no_kind.pt")
    with pytest.raises(ValueError, match="dda"):
        AttentionEncoder.from_checkpoint({**good, "kind": "dda"})
    bad_shape = {**good, "state_dict": {**good["state_dict"], "head.weight": torch.zeros(1, 32, 5, 5)}}
    bad_shape["sha256"] = weights_sha256(bad_shape)  # consistent, so the shape check is what refuses it
    with pytest.raises(ValueError, match="head.weight"):
        AttentionEncoder.from_checkpoint(bad_shape)
    missing = {**good, "state_dict": {k: v for k, v in good["state_dict"].items() if not k.startswith("dec1")}}
    missing["sha256"] = weights_sha256(missing)
    with pytest.raises(ValueError, match="dec1"):
        AttentionEncoder.from_checkpoint(missing)
    with pytest.raises(FileNotFoundError):
        AttentionEncoder.from_checkpoint(tmp_path / "nope.pt")
    from bulletrace.config import ConfigError

    def consistent(ck):  # re-checksummed, so the config check under test is what refuses it
        return {**ck, "sha256": weights_sha256(ck)}

    with pytest.raises(ConfigError, match="model_config.width"):
        AttentionEncoder.from_checkpoint(consistent({**good, "model_config": {**good["model_config"], "width": 3}}))
    with pytest.raises(ConfigError, match="model_config.input_size"):
        AttentionEncoder.from_checkpoint(consistent({**good, "model_config": {**good["model_config"],
                                                                              "input_size": "big"}}))


# --------------------------------------------------------------------------- data


def make_attention_episode(path, split, lap, n_frames=16, shape=(60, 80), seed=0, gap_frame=None):
    """Tiny episode: random frames with a bright blob where the (moving) gaze is; 60 Hz gaze."""
    rng = np.random.default_rng(seed)
    h, w = shape
    frame_t = np.arange(n_frames) / 15.0
    gaze_t = np.arange(int(n_frames * 4) + 4) / 60.0
    phase = rng.uniform(0, 2 * np.pi)
    gaze = np.stack([w / 2 + 0.3 * w * np.cos(2 * gaze_t + phase), h / 2 + 0.3 * h * np.sin(3 * gaze_t + phase)], 1)
    if gap_frame is not None:  # no gaze for the whole window of this frame -> invalid map
        j = int(round(frame_t[gap_frame] * 60))
        gaze[max(j - 12, 0):j + 13] = np.nan
    frames = rng.integers(0, 80, (n_frames, h, w, 3), dtype=np.uint8)
    v, u = np.mgrid[0:h, 0:w]
    for k, t in enumerate(frame_t):
        gu, gv = gaze[int(round(t * 60))]
        if np.isfinite(gu):
            frames[k][(u - gu) ** 2 + (v - gv) ** 2 < 25] = 250
    n = 20
    ep = Episode(t=np.arange(n) * 0.05, state=np.zeros((n, 13)), reference=np.zeros((n, 13)),
                 command=np.zeros((n, 4)), expert_command=np.zeros((n, 4)), policy_command=np.zeros((n, 4)),
                 expert_acting=np.ones(n, bool), frame_t=frame_t, frames=frames,
                 events={"gate_times": [], "collision": None, "lap_complete": True}, meta={"seed": seed})
    # Strings as bytes: write_episode stores numpy arrays, and h5py has no type for numpy str (<U).
    extras = {"gaze": {"t": gaze_t, "px": gaze}, "split": split.encode(), "lap": lap.encode()}
    write_episode(path, ep, extras)
    return frame_t, gaze_t, gaze


@pytest.fixture
def tiny_data(tmp_path):
    root = tmp_path / "data"
    specs = [("train", "lap_a", 6), ("train", "lap_b", None), ("train", "lap_c", 9), ("test", "lap_t1", 8),
             ("test", "lap_t2", None)]
    truth = {}
    for k, (split, lap, gap) in enumerate(specs):
        truth[lap] = make_attention_episode(root / f"{lap}.h5", split, lap, seed=k, gap_frame=gap)
    return root, truth


def test_dataset_builds_valid_maps_and_keeps_splits_apart(tiny_data):
    root, truth = tiny_data
    size = (30, 40)
    ds = AttentionDataset(root, size, split="train")
    assert set(ds.laps()) == {"lap_a", "lap_b", "lap_c"}
    assert len(ds) == 3 * 16 - 2  # two frames without gaze dropped
    assert not any(ds.lap(i).startswith("lap_t") for i in range(len(ds)))
    for i in range(len(ds)):
        item = ds[i]
        assert item["frame"].shape == (30, 40, 3) and item["map"].shape == size
        assert abs(float(item["map"].sum()) - 1) < 1e-4
    # Maps equal the reference construction with gaze rescaled from 60x80 to 30x40.
    frame_t, gaze_t, gaze = truth["lap_b"]
    ref, valid = attention_maps_for_frames(gaze_t, scale_gaze_px(gaze, (60, 80), size), frame_t, size)
    assert valid.all()
    got = np.stack([ds.map(i) for i in range(len(ds)) if ds.lap(i) == "lap_b"])
    np.testing.assert_allclose(got, ref, atol=1e-7)
    # The lazy (uncached) dataset agrees item for item.
    lazy = AttentionDataset(root, size, split="train", cache=False)
    assert len(lazy) == len(ds)
    for i in range(len(ds)):
        np.testing.assert_array_equal(lazy[i]["frame"], ds[i]["frame"])
        np.testing.assert_allclose(lazy[i]["map"], ds[i]["map"], atol=1e-7)
    test = AttentionDataset(root, size, split="test")
    assert set(test.laps()) == {"lap_t1", "lap_t2"} and len(test) == 2 * 16 - 1
    # Validation laps come from the train split only and never overlap training laps.
    infos = scan_episodes(root)
    tr, va = split_train_val_laps(infos, 0.3, seed=0)
    assert len(va) == 1 and not set(tr) & set(va) and set(tr) | set(va) == {"lap_a", "lap_b", "lap_c"}
    assert split_train_val_laps(infos, 0.3, 0, val_laps=["lap_c"]) == (["lap_a", "lap_b"], ["lap_c"])
    with pytest.raises(ValueError):
        split_train_val_laps(infos, 0.3, 0, val_laps=["lap_t1"])
    # lap_a's gap (frame 6) is on the stride, lap_c's (9) is not.
    assert len(AttentionDataset(infos, size, frame_stride=2)) == 3 * 8 - 1


def test_training_writes_checkpoints_and_resumes_exactly(tiny_data, tmp_path, monkeypatch):
    root, _ = tiny_data
    base = dict(input_size=(32, 48), batch_size=8, lr=1e-3, val_laps=("lap_c",), seed=1, checkpoint_every_s=0)
    full = train_attention(TrainConfig(out_dir=str(tmp_path / "full"), epochs=2, **base), root,
                           progress=False, log=None)
    assert full["n_train"] == 31 and full["n_val"] == 15 and full["val_laps"] == ["lap_c"]
    assert len(full["history"]) == 2 and np.isfinite(full["best_val_loss"])
    ck = torch.load(tmp_path / "full" / "last.pt", weights_only=True)
    assert ck["kind"] == "attention_net" and ck["epoch"] == 2 and ck["input_size"] == [32, 48]
    assert ck["train_config"]["lr"] == 1e-3 and "optimizer" in ck and ck["mean_map"].shape == (32, 48)
    assert (tmp_path / "full" / "best.pt").exists()
    # One epoch, then resume to two: same weights as two epochs in one go.
    half = TrainConfig(out_dir=str(tmp_path / "half"), epochs=1, **base)
    train_attention(half, root, progress=False, log=None)
    resumed = train_attention(TrainConfig(out_dir=str(tmp_path / "half"), epochs=2, **base), root, resume=True,
                              progress=False, log=None)
    assert len(resumed["history"]) == 2
    a = torch.load(tmp_path / "full" / "last.pt", weights_only=True)["state_dict"]
    b = torch.load(tmp_path / "half" / "last.pt", weights_only=True)["state_dict"]
    for k in a:
        torch.testing.assert_close(a[k], b[k], rtol=1e-5, atol=1e-6, msg=k)
    # Interrupted mid-epoch (after the 3rd step of epoch 1), then resumed: the same weights again.
    import bulletrace.vision.attention.train as at

    calls = {"n": 0}

    def failing_kl(*args):
        calls["n"] += 1
        if calls["n"] == 4:
            raise RuntimeError("simulated interruption")
        return kl_loss(*args)

    stop = dict(base, checkpoint_every_s=1e-9)
    with monkeypatch.context() as m:
        m.setattr(at, "kl_loss", failing_kl)
        with pytest.raises(RuntimeError, match="simulated"):
            train_attention(TrainConfig(out_dir=str(tmp_path / "cut"), epochs=2, **stop), root, progress=False,
                            log=None)
    assert torch.load(tmp_path / "cut" / "last.pt", weights_only=True)["step_in_epoch"] == 3
    with pytest.raises(ValueError, match="batch_size"):
        train_attention(TrainConfig(out_dir=str(tmp_path / "cut"), epochs=2, **dict(stop, batch_size=4)), root,
                        resume=True, progress=False, log=None)
    cut = train_attention(TrainConfig(out_dir=str(tmp_path / "cut"), epochs=2, **stop), root, resume=True,
                          progress=False, log=None)
    assert cut["history"][0]["resumed_at_step"] == 3
    c = torch.load(tmp_path / "cut" / "last.pt", weights_only=True)["state_dict"]
    for k in a:
        torch.testing.assert_close(a[k], c[k], rtol=1e-5, atol=1e-6, msg=k)
    enc = AttentionEncoder.from_checkpoint(tmp_path / "full" / "best.pt")
    assert enc.input_size == (32, 48)
    assert enc(np.zeros((1, 60, 80, 3), np.uint8)).shape == (1, 475)


def test_evaluation_baselines_and_outputs(tiny_data, tmp_path):
    root, truth = tiny_data
    size = (60, 80)  # the stored resolution: the perfect model below looks frames up by their bytes
    lookup = {}
    for lap in ("lap_t1", "lap_t2"):
        frame_t, gaze_t, gaze = truth[lap]
        maps, _ = attention_maps_for_frames(gaze_t, gaze, frame_t, size)
        with h5py.File(root / f"{lap}.h5") as f:
            frames = f["frames"][()]
        for fr, m in zip(frames, maps, strict=True):
            lookup[hashlib.sha1(fr.tobytes()).hexdigest()] = m

    def perfect(frames):
        return np.stack([lookup[hashlib.sha1(f.tobytes()).hexdigest()] for f in frames])

    res = evaluate_attention(perfect, root, train_data=root, batch_size=5)
    assert res["meta"]["n_frames"] == 31 and res["model"]["n"] == 31
    assert res["model"]["kl"] == pytest.approx(0.0, abs=1e-4)
    assert res["model"]["cc"] == pytest.approx(1.0, abs=1e-6)
    assert res["model"]["sim"] == pytest.approx(1.0, abs=1e-6)
    assert np.isfinite(res["mean_baseline"]["kl"]) and res["mean_baseline"]["kl"] > 0.1
    assert res["shuffled_baseline"]["kl"] > 0.1 and res["shuffled_baseline"]["cc"] < 0.99
    assert res["shuffled_baseline"]["n"] == 31
    table = format_table(res)
    for row in ("Model", "Mean baseline", "Shuffled baseline", "KL ↓", "CC ↑", "AUC-Judd ↑"):
        assert row in table
    md, js = save_results(res, tmp_path / "out" / "table")
    assert md.read_text() == table and js.exists()
    # A real (untrained) network runs through the same path, and the example figure is written.
    net = AttentionNet(AttentionNetConfig(input_size=(30, 40)), generator=torch.Generator().manual_seed(0))
    mean_map = np.full((30, 40), 1 / 1200)
    r = evaluate_attention(net, root, mean_map=mean_map, batch_size=8)
    assert np.isfinite(r["model"]["kl"]) and r["meta"]["size"] == [30, 40]
    assert r["mean_baseline"]["cc"] != r["mean_baseline"]["cc"]  # NaN: a uniform map has no correlation
    png = plot_examples(net, root, tmp_path / "ex.png", n=4, cols=2)
    assert png.stat().st_size > 1000


def test_pooled_map_features_centroid_and_spread():
    """A map with all its mass on two pixels: pooled values, centroid and spread by hand."""
    from bulletrace.vision.attention.encoder import pooled_map_features

    maps = torch.zeros(1, 1, 38, 50, dtype=torch.float64)
    # Pooled 2x2 to 19x25: cells (row 4, col 5) and (row 4, col 15) get half the mass each.
    maps[0, 0, 8, 10] = 0.5
    maps[0, 0, 9, 31] = 0.5
    f = pooled_map_features(maps, (19, 25))[0].numpy()
    pooled = f[:475].reshape(19, 25)
    assert pooled.sum() == pytest.approx(475.0) and pooled[4, 5] == pytest.approx(237.5)
    assert pooled[4, 15] == pytest.approx(237.5)
    # Cell centres in [-1, 1]: x = -1 + (2c + 1)/25, y = -1 + (2r + 1)/19.
    x5, x15, y4 = -1 + 11 / 25, -1 + 31 / 25, -1 + 9 / 19
    np.testing.assert_allclose(f[475:], [(x5 + x15) / 2, y4, abs(x15 - x5) / 2, 0.0], atol=1e-9)


def test_map_features_mode_of_the_encoder():
    from bulletrace.vision.attention.encoder import pooled_map_features

    g = torch.Generator().manual_seed(0)
    net = AttentionNet(AttentionNetConfig(input_size=(120, 160)), generator=g)
    frames = np.random.default_rng(0).integers(0, 255, (2, 120, 160, 3), dtype=np.uint8)
    enc = AttentionEncoder(net, features="map")
    f = enc(frames)
    assert f.shape == (2, 479) and enc.feature_dim == 479
    np.testing.assert_allclose(f[:, :475].mean(axis=1), 1.0, rtol=1e-5)
    assert np.all(np.abs(f[:, 475:477]) < 1) and np.all(f[:, 477:] > 0)
    # The same as pooling the full-resolution prediction (decoded at half size here): centroids within 2 %.
    full = torch.from_numpy(enc.predict_maps(frames))[:, None]
    ref = pooled_map_features(full, (19, 25)).numpy()
    np.testing.assert_allclose(f[:, 475:477], ref[:, 475:477], atol=0.02)
    with pytest.raises(ValueError, match="encoder, map"):
        AttentionEncoder(net, features="maps")
