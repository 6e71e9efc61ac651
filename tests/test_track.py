"""Track files: the flat figure-eight loads, and bad files name the file and the field."""

import numpy as np
import pytest
import yaml

from bulletrace.config import ConfigError
from bulletrace.sim.scenery import gate_urdf
from bulletrace.sim.track import WORLDS_DIR, load_track

pytestmark = pytest.mark.unit  # make test-fast


def write(tmp_path, data) -> str:
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(data))
    return str(path)


def flat_data():
    return yaml.safe_load((WORLDS_DIR / "flat.yaml").read_text())


def test_flat_track_matches_design():
    t = load_track("flat")
    assert t.n_gates == 10
    np.testing.assert_allclose(t.positions[7], [25.0, 0.0, 2.1])
    assert np.degrees(t.yaws[1]) == pytest.approx(-135.0)
    assert (t.sizes == 2.5).all()


def test_next_gate_lies_ahead_of_each_gates_flight_direction():
    # The yaw signs agree with the gate order: flying through gate i along its yaw heads
    # towards gate i+1, never away from it (lap-level crossing is tested in test_trajectory).
    t = load_track("flat")
    for i in range(t.n_gates):
        d = t.positions[(i + 1) % t.n_gates] - t.positions[i]
        assert d @ t.normals[i] > 0, i


def test_shipped_gate_urdf_is_the_generated_one():
    assert (WORLDS_DIR / "gate.urdf").read_text() == gate_urdf(2.5, 0.2)


@pytest.mark.parametrize("mutate,field,expected", [
    (lambda d: d["gates"][3].pop("yaw_deg"), "gates[3].yaw_deg", "a value"),
    (lambda d: d["gates"][2].update(position="here"), "gates[2].position", "a list of 3 items"),
    (lambda d: d["gates"][1].update(size="big"), "gates[1].size", "a finite number"),
    (lambda d: d["gates"][5].update(position=[29.5, 0, 2.1]), "gates[5].position", "inside the arena"),
    (lambda d: d["gates"][0].update(position=[0, 0, 0.5]), "gates[0].position", "inside the arena"),
    (lambda d: d["arena"].update(x=[30, -30]), "arena.x", "low < high"),
    (lambda d: d["start"].update(velocity=[float("nan"), 0, 0]), "start.velocity[0]", "a finite number"),
    (lambda d: d.pop("start"), "start", "a value"),
    (lambda d: d.update(gatez=[]), "gatez", "known fields"),
])
def test_bad_track_file_names_file_and_field(tmp_path, mutate, field, expected):
    data = flat_data()
    mutate(data)
    path = write(tmp_path, data)
    with pytest.raises(ConfigError) as e:
        load_track(path)
    msg = str(e.value)
    assert path in msg and f"'{field}'" in msg and expected in msg
    assert e.value.field == field


def test_missing_file_is_a_config_error(tmp_path):
    with pytest.raises(ConfigError, match="existing YAML file"):
        load_track(str(tmp_path / "nope.yaml"))


def test_next_gate_follows_the_race_record():
    from bulletrace.sim.race import next_gate_at

    times = [1.0, 2.0, 3.5]
    got = next_gate_at(times, np.array([0.0, 1.0, 1.5, 3.4, 3.5, 9.0]), n_gates=3)
    np.testing.assert_array_equal(got, [0, 1, 1, 2, 2, 2])  # a gate passed at t counts from t; the last stays
    assert next_gate_at([], 5.0, 10) == 0
