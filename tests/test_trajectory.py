"""Reference laps: flatness, gates, limits, storage and regeneration (bulletrace.trajectory)."""

from __future__ import annotations

import numpy as np
import pytest

from bulletrace import trajectory as tj
from bulletrace.geometry import GRAVITY, quat_to_rot, yaw_of
from bulletrace.sim.track import WORLDS_DIR, load_track
from bulletrace.trajectory.lapsets import _manifest_setup

FLAT_DIR = tj.LAPS_DIR / "flat"


@pytest.fixture(scope="module")
def flat():
    return load_track("flat")


@pytest.fixture(scope="module")
def manifest():
    return tj.read_manifest(FLAT_DIR)


@pytest.fixture(scope="module")
def poly_lap(flat, manifest):
    """train_00 rebuilt as a polynomial lap from the stored plan and its seed."""
    params, limits, plan = _manifest_setup(manifest)
    e = manifest["laps"][0]
    return tj.make_lap(flat, e["seed"], e["target_lap_time"], params, limits, plan)


def test_flatness_consistency(poly_lap):
    t = np.linspace(poly_lap.t0 + 0.01, poly_lap.t_end - 0.01, 400)
    h = 1e-4
    s, sp, sm = poly_lap.sample(t), poly_lap.sample(t + h), poly_lap.sample(t - h)
    scale = np.abs(s.v).max()
    assert np.abs((sp.p - sm.p) / (2 * h) - s.v).max() < 1e-5 * scale
    assert np.abs((sp.v - sm.v) / (2 * h) - s.a).max() < 1e-5 * np.abs(s.a).max()
    assert np.abs((sp.a - sm.a) / (2 * h) - s.j).max() < 1e-4 * np.abs(s.j).max()
    np.testing.assert_allclose(np.linalg.norm(s.q, axis=1), 1.0, atol=1e-12)
    r = quat_to_rot(s.q)
    np.testing.assert_allclose(r[:, :, 2] * s.thrust[:, None] - [0, 0, GRAVITY], s.a, atol=1e-6)
    # Body rates: Rᵀ Ṙ = [ω]×, Ṙ by central differences of the attitude.
    w = np.einsum("nji,njk->nik", r, (quat_to_rot(sp.q) - quat_to_rot(sm.q)) / (2 * h))
    omega_fd = np.stack([w[:, 2, 1], w[:, 0, 2], w[:, 1, 0]], axis=1)
    assert np.abs(omega_fd - s.omega).max() < 1e-5
    # Body y is horizontal and perpendicular to the heading x_c (the standard yaw map).
    yaw = np.arctan2(s.v[:, 1], s.v[:, 0])
    xc = np.stack([np.cos(yaw), np.sin(yaw), np.zeros_like(yaw)], axis=1)
    assert np.abs(np.sum(r[:, :, 1] * xc, axis=1)).max() < 1e-9


def test_heading_follows_velocity_and_is_continuous(poly_lap):
    s = poly_lap.sample(poly_lap.sample_times(100.0))
    heading = np.arctan2(s.v[:, 1], s.v[:, 0])
    r = quat_to_rot(s.q)
    # R = Rz(ψ) Rx(φ) Ry(θ): ψ = atan2(-R01, R11) is the heading of the motion ...
    yaws = np.arctan2(-r[:, 0, 1], r[:, 1, 1])
    assert np.abs(np.angle(np.exp(1j * (yaws - heading)))).max() < 1e-9
    # ... and the horizontal velocity lies in the body x-z plane, ahead of the camera.
    vh = np.column_stack([s.v[:, :2], np.zeros(len(s.v))])
    assert np.abs(np.sum(r[:, :, 1] * vh, axis=1)).max() < 1e-6
    assert np.min(np.sum(r[:, :, 0] * vh, axis=1)) > 0
    # The body x axis's own projection stays within ~35° of the heading.
    dev = np.angle(np.exp(1j * (np.array([yaw_of(q) for q in s.q]) - heading)))
    assert np.abs(dev).max() < np.radians(35)
    # The heading wraps through ±π (atan2 jumps); q stays sign-continuous, ω has no jumps.
    assert np.abs(np.diff(heading)).max() > np.pi and np.ptp(np.unwrap(heading)) > 1.4 * np.pi
    assert np.min(np.sum(s.q[1:] * s.q[:-1], axis=1)) > 0.99
    assert np.abs(np.diff(s.omega, axis=0)).max() < 0.5


def test_gates_passed_in_order_with_margin(poly_lap, flat, manifest):
    times, pts = tj.gate_crossings(poly_lap, flat)
    assert len(times) == flat.n_gates
    assert np.all(np.diff(times) > 0)
    assert np.all(flat.sizes / 2 - np.abs(pts[:, 1:]).max(axis=1) >= 0.3)
    np.testing.assert_allclose(times, poly_lap.gate_times, atol=2e-4)
    e = manifest["laps"][0]
    assert poly_lap.lap_time == pytest.approx(e["lap_time"], abs=1e-9)
    assert poly_lap.lap_time == pytest.approx(poly_lap.gate_times[-1] - poly_lap.gate_times[0])
    # Flying start and finish: steady flight 3 m before gate 0 and after the last gate.
    ends = poly_lap.sample(np.array([poly_lap.t0, poly_lap.t_end]))
    np.testing.assert_allclose(ends.a, 0.0, atol=1e-9)
    np.testing.assert_allclose(ends.omega, 0.0, atol=1e-9)
    assert np.linalg.norm(ends.v, axis=1).min() > 8.0
    assert flat.to_gate_frame(0, ends.p[0])[0] == pytest.approx(-3.0, abs=0.05)
    assert flat.to_gate_frame(flat.n_gates - 1, ends.p[1])[0] == pytest.approx(3.0, abs=0.05)


def test_stored_laps_meet_limits_and_paper_times(flat, manifest):
    limits = tj.Limits(**manifest["limits"])
    assert limits.thrust_max == pytest.approx(0.9 * 21.7) and limits.rate_max == pytest.approx(5.4)
    assert len(manifest["laps"]) == 36
    achieved = {"train": [], "test": []}
    for e in manifest["laps"]:
        lap = tj.load_lap(FLAT_DIR / e["file"])
        assert len(lap.gate_times) == flat.n_gates
        rep = tj.check_feasibility(lap, flat, limits, rate_hz=200.0)
        assert rep.ok, (e["file"], rep.violations)
        assert rep.min_frame_clearance >= 0.3 and rep.z_min >= 0.5
        assert abs(lap.lap_time - e["lap_time"]) < 2e-3
        achieved[e["split"]].append(e["lap_time"])
        if e["target_feasible"]:
            assert e["lap_time"] == e["target_lap_time"]
    for split, times in achieved.items():
        stats = tj.PAPER_LAP_STATS[split]
        assert len(times) == 18
        assert np.median(times) == pytest.approx(stats["median"], abs=0.011)
        assert min(times) == pytest.approx(stats["min"], abs=0.011)
        assert max(times) == pytest.approx(stats["max"], abs=0.011)


# Stored laps regenerate to within tj.REGENERATION_RTOL / ATOL (|a - b| <= 1e-6 + 1e-6 |b|), not
# byte for byte: the minimum-snap block solve amplifies last-bit differences of the BLAS
# kernels. Measured on an AVX-512 Xeon (numpy 2.4.6's OpenBLAS) against the stored files of
# flat train_00/test_17/train_05/test_03 and tight train_00/test_00/test_03: 3-14 % of the
# values differ, each by one unit in the 9th significant digit (%.9g): at most 1e-7 for p, v,
# a, c (|x| up to 25), 2e-8 for ω, 1e-9 for q, none for t; largest |a - b| / (1e-6 + 1e-6 |b|)
# 0.016. Full-precision laps from other OpenBLAS kernels (OPENBLAS_CORETYPE Haswell, Prescott)
# differ by at most 4e-8 (a), 3e-8 (c), 2e-8 (ω), 6e-9 (v), 2e-9 (p, q). So the tolerance has
# ~60x headroom, yet stays below 2.6e-5 for every stored value (|x| <= 25): a change of 1e-4
# anywhere is caught (test_regeneration_check_catches_a_1e-4_change).
REGENERATED = [("flat", "train_00"), ("flat", "test_17"), ("tight", "train_00")]


@pytest.mark.parametrize("track,name", REGENERATED, ids=[f"{t}-{n}" for t, n in REGENERATED])
def test_stored_laps_regenerate_within_tolerance(track, name):
    lap_dir = tj.LAPS_DIR / track
    diff = tj.compare_lap_csv(tj.regenerate_lap(lap_dir, name), (lap_dir / f"{name}.csv").read_text())
    assert diff.ok, diff.problems
    assert diff.columns == list(tj.CSV_COLUMNS) and diff.rows > 500
    assert diff.max_excess <= 1.0


def _largest_value(path):
    """(data row, column index) of the value of largest magnitude in a lap CSV (the loosest check)."""
    data = np.loadtxt(path, delimiter=",", skiprows=1)
    r, c = np.unravel_index(int(np.argmax(np.abs(data))), data.shape)
    return int(r), int(c)


@pytest.mark.parametrize("where", ["largest", "zero"])
def test_regeneration_check_catches_a_1e_4_change(flat, tmp_path, where):
    lap_dir = tmp_path / "flat"
    lap_dir.mkdir()
    for f in ("manifest.yaml", "train_00.csv"):
        (lap_dir / f).write_text((FLAT_DIR / f).read_text())
    regenerated = tj.regenerate_lap(lap_dir, "train_00", flat)
    assert tj.compare_lap_csv(regenerated, (lap_dir / "train_00.csv").read_text()).ok
    # Perturb one stored value by 1e-4: the largest |value| (the relative term is largest
    # there: 1e-6 + 1e-6 * 24.6 = 2.6e-5) or the ax = 0 of the steady first row (atol only).
    path = lap_dir / "train_00.csv"
    row, col = _largest_value(path) if where == "largest" else (0, tj.CSV_COLUMNS.index("ax"))
    lines = path.read_text().splitlines(keepends=True)
    values = lines[1 + row].rstrip("\n").split(",")
    values[col] = tj.CSV_FLOAT_FORMAT % (float(values[col]) + 1e-4)
    lines[1 + row] = ",".join(values) + "\n"
    path.write_text("".join(lines))
    diff = tj.compare_lap_csv(regenerated, path.read_text())
    assert not diff.ok
    assert diff.n_over == 1 and diff.worst == (row, tj.CSV_COLUMNS[col])
    assert diff.max_abs[tj.CSV_COLUMNS[col]] == pytest.approx(1e-4, rel=0.01)
    assert diff.max_excess > 3.0


def test_compare_lap_csv_reports_layout_changes():
    text = (FLAT_DIR / "train_00.csv").read_text()
    assert tj.compare_lap_csv(text, text).max_excess == 0.0
    lines = text.splitlines(keepends=True)
    assert not tj.compare_lap_csv("".join(lines[:-1]), text).ok  # a row missing
    renamed = lines[0].replace("wz", "wy", 1)
    assert not tj.compare_lap_csv("".join([renamed, *lines[1:]]), text).ok
    nan_row = ",".join(["nan"] * len(tj.CSV_COLUMNS)) + "\n"
    assert not tj.compare_lap_csv("".join([*lines[:-1], nan_row]), text).ok


def test_csv_round_trip(poly_lap, tmp_path):
    path = tmp_path / "lap.csv"
    poly_lap.to_csv(path)
    header = path.read_text().splitlines()[0]
    assert header == ",".join(tj.CSV_COLUMNS)
    lap = tj.load_lap(path)
    assert lap.t0 == 0.0 and lap.t_end == pytest.approx(poly_lap.t_end, abs=1e-6)
    t = np.linspace(0, poly_lap.t_end, 777)
    a, b = poly_lap.sample(t), lap.sample(t)
    assert np.abs(a.p - b.p).max() < 1e-5
    assert np.abs(a.v - b.v).max() < 1e-3
    assert np.abs(a.a - b.a).max() < 0.02
    assert np.abs(np.abs(np.sum(a.q * b.q, axis=1)) - 1).max() < 1e-6
    assert np.abs(a.omega - b.omega).max() < 0.05
    assert np.abs(a.thrust - b.thrust).max() < 0.02
    # A log with only t, p, q: v, a, ω and c are derived.
    data = np.loadtxt(path, delimiter=",", skiprows=1)
    minimal = tmp_path / "pilot.csv"
    np.savetxt(minimal, data[:, :8], fmt="%.9g", delimiter=",", header="t,px,py,pz,qw,qx,qy,qz", comments="")
    log = tj.load_lap(minimal, load_track("flat"))
    c = log.sample(t[5:-5])
    ref = poly_lap.sample(t[5:-5])
    assert np.abs(c.v - ref.v).max() < 0.02
    assert np.abs(c.omega - ref.omega).max() < 0.2
    assert np.abs(c.thrust - ref.thrust).max() < 0.5
    np.testing.assert_allclose(log.gate_times, poly_lap.gate_times, atol=2e-3)


def test_sample_interface(poly_lap):
    lap_csv = tj.load_lap(FLAT_DIR / "train_00.csv")
    for lap in (poly_lap, lap_csv):
        s = lap.sample(1.0)
        assert s.p.shape == (1, 3) and s.q.shape == (1, 4) and s.thrust.shape == (1,)
        s = lap.sample(np.linspace(-1.0, lap.t_end + 1.0, 21))
        assert s.t.shape == (21,) and s.omega.shape == (21, 3) and s.j.shape == (21, 3)
        assert s.t[0] == -1.0 and s.t[-1] == lap.t_end + 1.0
        # Outside the lap: a straight line at the end velocity.
        start, end = lap.sample(lap.t0), lap.sample(lap.t_end)
        np.testing.assert_allclose(s.p[0], start.p[0] - (lap.t0 + 1.0) * start.v[0], atol=1e-9)
        np.testing.assert_allclose(s.p[-1], end.p[0] + 1.0 * end.v[0], atol=1e-9)
        assert np.all(s.omega[0] == 0) and np.all(s.a[-1] == 0)


def test_quantile_matched_times():
    for split, s in tj.PAPER_LAP_STATS.items():
        v = tj.quantile_matched_times(s["median"], s["min"], s["max"], 18)
        assert len(v) == 18 and np.all(np.diff(v) >= 0)
        assert np.median(v) == pytest.approx(s["median"], abs=1e-9)
        assert v.min() == s["min"] and v.max() == s["max"], split


def test_infeasible_target_is_slowed_to_fastest(flat, manifest):
    params, limits, plan = _manifest_setup(manifest)
    lap = tj.make_lap(flat, 7, 8.0, params, limits, plan)
    assert not lap.meta["target_feasible"]
    assert lap.lap_time == pytest.approx(lap.meta["lap_time"], abs=1e-6)
    assert plan.fastest_lap_time - 1e-3 <= lap.meta["lap_time"] < plan.fastest_lap_time + 0.01
    assert tj.check_feasibility(lap, flat, limits).ok


def test_generator_on_tight_track():
    track = load_track(WORLDS_DIR / "tight.yaml")
    assert track.n_gates == 7 and 2.0 in track.sizes and np.ptp(track.positions[:, 2]) >= 2.0
    params = tj.LapParams(plan_max_iter=8)
    plan = tj.nominal_plan(track, params)
    laps = tj.generate_laps(track, {"train": 2}, seed=3, params=params, plan=plan)
    for g in laps:
        assert g.report.ok, g.report.violations
        assert g.report.gates_passed == 7
        assert g.lap_time >= g.target_lap_time - 1e-9


def test_a_start_near_the_floor_is_warned(flat):
    """The flights start 0.5 s before a lap on its straight continuation: the shipped laps start
    1-1.6 m up (no warning); looked at 2 s back, train_00's start is 0.39 m up and is named."""
    from types import SimpleNamespace

    from bulletrace.trajectory.lapsets import low_starts

    laps = [SimpleNamespace(name=n, lap=tj.load_lap(tj.lap_dir("flat") / f"{n}.csv", flat))
            for n in ("train_00", "train_06", "test_00")]
    assert low_starts(laps) == []
    lines = low_starts(laps[:1], lead_s=2.0)
    assert len(lines) == 1 and lines[0].startswith("train_00: the flights start 2 s before the lap at z = 0.39 m")


def test_load_laps_reads_each_lap_as_load_lap_does_with_the_manifest_read_once(monkeypatch):
    from bulletrace.trajectory import lapfile

    track = load_track("flat")
    folder = tj.lap_dir(track.source)
    names = ["train_00", "train_03", "test_01"]
    reads = []
    real = lapfile.read_manifest
    monkeypatch.setattr(lapfile, "read_manifest", lambda p: reads.append(p) or real(p))
    laps = tj.load_laps(folder, names, track)
    assert len(reads) == 1
    for name in names:
        one = tj.load_lap(folder / f"{name}.csv", track)
        got = laps[name]
        np.testing.assert_allclose(got._t, one._t, rtol=0, atol=1e-12)
        np.testing.assert_allclose(got._table, one._table, rtol=0, atol=1e-12)
        np.testing.assert_allclose(got.gate_times, one.gate_times, rtol=0, atol=1e-12)
        assert (got.t0, got.t_end, got.meta) == (one.t0, one.t_end, one.meta)
