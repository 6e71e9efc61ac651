"""A corpus of malformed inputs: each gives one clear error naming the thing and what was expected.

Track files (mutations of the shipped ``worlds/flat.yaml`` and ``worlds/tight.yaml``),
quadrotor configs, world commands and states, gymnasium actions and checkpoint files.
Every case asserts the documented exception type (and that no other type escapes) and
that the message names the file or field and the expectation. The "good" controls at
the end of each section keep the corpus from passing vacuously.
"""

from __future__ import annotations

import copy
import math
import re
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pybullet as pb
import pytest
import torch
import yaml

from bulletrace.config import ConfigError, from_mapping, load_yaml
from bulletrace.flights.envs import RaceEnv
from bulletrace.geometry import GRAVITY, quat_from_yaw
from bulletrace.sim.quadrotor import QuadrotorConfig
from bulletrace.sim.scenery import gate_urdf, gate_urdf_file
from bulletrace.sim.track import (
    DRONE_RADIUS,
    WORLDS_DIR,
    GateSpec,
    distance_to_frame,
    frame_bars,
    frames_overlap,
    load_track,
)
from bulletrace.sim.world import QuadState, World, WorldConfig
from bulletrace.vision.attention.encoder import AttentionEncoder
from bulletrace.vision.attention.net import (
    AttentionNet,
    AttentionNetConfig,
    CheckpointError,
    load_checkpoint,
    make_checkpoint,
    model_from_checkpoint,
    weights_sha256,
)

pytestmark = pytest.mark.unit  # make test-fast


def expect(exc_type: type[BaseException], fn, *patterns: str) -> BaseException:
    """Call ``fn``; it must raise ``exc_type`` (nothing else) with a message matching every pattern."""
    try:
        fn()
    except exc_type as e:
        err = e
    except Exception as e:  # any other type escaping is a failure of the corpus
        pytest.fail(f"expected {exc_type.__name__}, got {type(e).__name__}: {e}")
    else:
        pytest.fail(f"expected {exc_type.__name__}, nothing was raised")
    msg = str(err)
    for p in patterns:
        assert re.search(p, msg), f"{p!r} not in {msg!r}"
    return err


# ================================================================== track files

def track_data(name: str) -> dict:
    return yaml.safe_load((WORLDS_DIR / f"{name}.yaml").read_text())


def track_text(name: str) -> str:
    return (WORLDS_DIR / f"{name}.yaml").read_text()


def setp(path: str, value):
    """Mutation setting the dotted/indexed ``path`` (e.g. ``gates[2].yaw_deg``) to ``value``."""
    keys = [int(k) if k.isdigit() else k for k in re.findall(r"[^.\[\]]+", path)]

    def mutate(d):
        for k in keys[:-1]:
            d = d[k]
        d[keys[-1]] = value
    return mutate


def drop(path: str):
    keys = [int(k) if k.isdigit() else k for k in re.findall(r"[^.\[\]]+", path)]

    def mutate(d):
        for k in keys[:-1]:
            d = d[k]
        del d[keys[-1]]
    return mutate


def copy_gate(src: int, dst: int | None, **changes):
    """Mutation putting a copy of gate ``src`` (with ``changes``) at index ``dst`` (None: appended)."""
    def mutate(d):
        g = {**copy.deepcopy(d["gates"][src]), **changes}
        if dst is None:
            d["gates"].append(g)
        else:
            d["gates"][dst] = g
    return mutate


def move_centre_gates(c: float):
    """The flat figure-eight's four centre gates, at (±1.3, ±1.3), moved to (±c, ±c)."""
    def mutate(d):
        for i in (0, 4, 5, 9):
            x, y, z = d["gates"][i]["position"]
            d["gates"][i]["position"] = [math.copysign(c, x), math.copysign(c, y), z]
    return mutate


def start_near_bar(gate: int, offset: tuple[float, float, float]):
    """Mutation placing the start at gate ``gate``'s centre + ``offset`` in the gate's frame (x, y, z)."""
    def mutate(d):
        g = d["gates"][gate]
        yaw = math.radians(g["yaw_deg"])
        n, lat = np.array([math.cos(yaw), math.sin(yaw), 0]), np.array([-math.sin(yaw), math.cos(yaw), 0])
        p = np.array(g["position"], float) + offset[0] * n + offset[1] * lat + [0, 0, offset[2]]
        d["start"]["position"] = p.tolist()
    return mutate


# (id, base track, mutation of the parsed mapping, field, regex of the expectation)
DATA_CASES = [
    # gates at the same place / overlapping
    ("dup-gate-flat", "flat", copy_gate(2, 3), "gates[3].position", r"different place from gates\[2\]"),
    ("dup-gate-appended-tight", "tight", copy_gate(0, None), "gates[7].position", r"different place from gates\[0\]"),
    ("overlap-shifted-flat", "flat", copy_gate(1, 2, position=[-17.7, 9.7, 2.1]), "gates[2].position",
     r"does not overlap the frame of gates\[1\]"),
    ("overlap-crossing-tight", "tight", copy_gate(3, None, yaw_deg=90, position=[10.0, 8.0, 4.3]),
     "gates[7].position", r"does not overlap the frame of gates\[3\]"),
    ("overlap-inside-opening-tight", "tight", copy_gate(1, None, size=1.0, position=[4.0, -8.1, 2.6]),
     "gates[7].position", r"does not overlap the frame of gates\[1\]"),
    ("overlap-centre-gates-flat", "flat", move_centre_gates(1.0), "gates[4].position",
     r"does not overlap the frame of gates\[0\]"),
    ("overlap-stacked-tight", "tight", copy_gate(4, None, position=[0.0, 4.0, 4.5]), "gates[7].position",
     r"does not overlap the frame of gates\[4\]"),
    # the start in (or too close to) a gate frame, or in the floor
    ("start-in-top-bar-flat", "flat", start_near_bar(0, (0.0, 0.0, 1.35)), "start.position",
     r"clear of every gate frame.*0 m from the frame of gates\[0\]"),
    ("start-in-side-bar-tight", "tight", start_near_bar(0, (0.05, -1.35, 0.0)), "start.position",
     r"clear of every gate frame.*gates\[0\]"),
    ("start-grazing-bar-tight", "tight", start_near_bar(5, (0.0, 1.2 + 0.1, 0.0)), "start.position",
     rf"at least {DRONE_RADIUS} m .*gates\[5\]"),
    ("start-on-floor-flat", "flat", setp("start.position", [5.0, -4.0, 0.0]), "start.position",
     r"above the\s+floor at z = 0"),
    ("start-below-floor-tight", "tight", setp("start.position", [-16.0, -8.0, -1.0]), "start.position",
     r"inside the arena"),
    # absurd or non-finite angles
    ("yaw-1e300-flat", "flat", setp("gates[4].yaw_deg", 1e300), "gates[4].yaw_deg", r"within \[-360, 360\]"),
    ("yaw-720-tight", "tight", setp("gates[1].yaw_deg", 720.0), "gates[1].yaw_deg", r"within \[-360, 360\]"),
    ("yaw-nan-flat", "flat", setp("gates[0].yaw_deg", float("nan")), "gates[0].yaw_deg", r"a finite number"),
    ("yaw-inf-tight", "tight", setp("gates[6].yaw_deg", float("inf")), "gates[6].yaw_deg", r"a finite number"),
    ("start-yaw-minus-1e300-flat", "flat", setp("start.yaw_deg", -1e300), "start.yaw_deg", r"within \[-360, 360\]"),
    ("yaw-string-tight", "tight", setp("gates[2].yaw_deg", "north"), "gates[2].yaw_deg", r"a finite number"),
    # positions and sizes
    ("position-1e300-flat", "flat", setp("gates[5].position", [1e300, 0.0, 2.1]), "gates[5].position",
     r"inside the arena"),
    ("position-nan-tight", "tight", setp("gates[3].position", [10.0, float("nan"), 4.0]), "gates[3].position[1]",
     r"a finite number"),
    ("position-two-items-flat", "flat", setp("gates[1].position", [1.0, 2.0]), "gates[1].position",
     r"a list of 3 items"),
    ("position-string-item-tight", "tight", setp("gates[0].position", [-12.0, "minus eight", 2.0]),
     "gates[0].position[1]", r"a finite number"),
    ("position-huge-int-flat", "flat", setp("gates[2].position", [10**400, 0, 2]), "gates[2].position[0]",
     r"a finite number"),
    ("size-negative-flat", "flat", setp("gates[1].size", -2.5), "gates[1].size", r"a positive opening size"),
    ("size-zero-tight", "tight", setp("gates[5].size", 0.0), "gates[5].size", r"a positive opening size"),
    ("size-1e300-tight", "tight", setp("gates[2].size", 1e300), "gates[2].size", r"an opening in \[0.5, 20\] m"),
    ("size-1e-9-tight", "tight", setp("gates[2].size", 1e-9), "gates[2].size", r"an opening in \[0.5, 20\] m"),
    ("size-string-flat", "flat", setp("gates[3].size", "big"), "gates[3].size", r"a finite number"),
    ("size-inf-flat", "flat", setp("gates[3].size", float("-inf")), "gates[3].size", r"a finite number"),
    ("frame-width-negative-tight", "tight", setp("frame_width", -0.2), "frame_width", r"a positive width"),
    ("frame-width-1e300-flat", "flat", setp("frame_width", 1e300), "gates[0].position", r"lies inside the arena"),
    # the arena
    ("arena-1e300-flat", "flat", setp("arena.x", [-1e300, 1e300]), "arena.x", r"bounds within ±10000 m"),
    ("arena-reversed-tight", "tight", setp("arena.z", [7.0, 0.0]), "arena.z", r"low < high"),
    ("arena-string-flat", "flat", setp("arena.y", "wide"), "arena.y", r"a list of 2 items"),
    ("arena-nan-tight", "tight", setp("arena.x", [float("nan"), 20.0]), "arena.x[0]", r"a finite number"),
    # scenery
    ("seed-negative-flat", "flat", setp("scenery.seed", -1), "scenery.seed", r"an integer in \[0, 2\*\*32\)"),
    ("seed-2-32-tight", "tight", setp("scenery.seed", 2**32), "scenery.seed", r"an integer in \[0, 2\*\*32\)"),
    ("seed-float-flat", "flat", setp("scenery.seed", 1.5), "scenery.seed", r"an integer"),
    ("seed-string-tight", "tight", setp("scenery.seed", "zero"), "scenery.seed", r"an integer"),
    ("props-negative-flat", "flat", setp("scenery.props", -3), "scenery.props", r"an integer in \[0, 1000\]"),
    ("props-1e9-tight", "tight", setp("scenery.props", 10**9), "scenery.props", r"an integer in \[0, 1000\]"),
    ("walls-string-flat", "flat", setp("scenery.walls", "yes"), "scenery.walls", r"true or false"),
    # structure
    ("no-gates-tight", "tight", setp("gates", []), "gates", r"at least one gate"),
    ("gates-mapping-flat", "flat", setp("gates", {"a": 1}), "gates", r"a list"),
    ("gate-typo-field-tight", "tight", setp("gates[2].yaw", 75), "gates[2].yaw", r"one of the known fields"),
    ("name-number-flat", "flat", setp("name", 42), "name", r"a string"),
    ("no-arena-tight", "tight", drop("arena"), "arena", r"a value \(required field"),
    # the start's motion
    ("start-velocity-1e300-flat", "flat", setp("start.velocity", [1e300, 0.0, 0.0]), "start.velocity",
     r"a start speed of at most 100 m/s"),
    ("start-velocity-inf-tight", "tight", setp("start.velocity", [0.0, float("inf"), 0.0]), "start.velocity[1]",
     r"a finite number"),
]


def latin1(name):
    return track_text(name).replace("name: " + name, "name: café").encode("latin-1")


def dup_line(name, after: str, line: str):
    """Text with ``line`` inserted after the first line starting with ``after``."""
    out = []
    done = False
    for ln in track_text(name).splitlines():
        out.append(ln)
        if not done and ln.startswith(after):
            out.append(line)
            done = True
    assert done
    return ("\n".join(out) + "\n").encode()


def dup_in_gate(name, gate: int, extra: str):
    lines = track_text(name).splitlines()
    idx = [i for i, ln in enumerate(lines) if ln.lstrip().startswith("- {position")][gate]
    lines[idx] = lines[idx].rstrip("}") + ", " + extra + "}"
    return ("\n".join(lines) + "\n").encode()


# (id, file bytes, field, regex of the expectation)
RAW_CASES = [
    ("latin1-flat", lambda: latin1("flat"), "<file>", r"a UTF-8 text file \(byte 0xe9 on line \d+"),
    ("latin1-tight", lambda: latin1("tight"), "<file>", r"a UTF-8 text file .*Latin-1"),
    ("random-bytes", lambda: np.random.default_rng(0).integers(0, 256, 4096, dtype=np.uint8).tobytes(), "<file>",
     r"a UTF-8 text file"),
    ("utf16-flat", lambda: track_text("flat").encode("utf-16"), "<file>", r"a UTF-8 text file \(byte 0xff"),
    ("nul-byte-tight", lambda: track_text("tight").replace("name: tight", "name: ti\x00ght").encode(), "<file>",
     r"a UTF-8 text file without control characters \(character #x0000 on line \d+"),
    ("gzip-magic", lambda: b"\x1f\x8b\x08\x00" + bytes(60), "<file>", r"a UTF-8 text file"),
    ("empty-file", lambda: b"", "<top level>", r"a mapping, got 'NoneType'"),
    ("list-top-level", lambda: b"- 1\n- 2\n", "<top level>", r"a mapping, got 'list'"),
    ("unclosed-bracket-flat", lambda: track_text("flat").replace("[-30, 30]", "[-30, 30").encode(), "<file>",
     r"valid YAML"),
    ("bad-timestamp-tight", lambda: track_text("tight").replace("name: tight", "name: 2024-13-45").encode(),
     "<file>", r"valid YAML \(ValueError: month must be in 1\.\.12\)"),
    ("two-documents-flat", lambda: (track_text("flat") + "---\nname: again\n").encode(), "<file>", r"valid YAML"),
    ("dup-top-key-flat", lambda: dup_line("flat", "name:", "name: flat2"), "name",
     r"each key once per mapping \(duplicate key 'name' at line 4 column 1, first at line 3 column 1\)"),
    ("dup-gate-key-tight", lambda: dup_in_gate("tight", 2, "yaw_deg: 90"), "gates[2].yaw_deg",
     r"duplicate key 'yaw_deg'"),
    ("dup-gate-key-flat", lambda: dup_in_gate("flat", 7, "position: [0, 0, 2]"), "gates[7].position",
     r"duplicate key 'position'"),
    ("dup-arena-key-tight", lambda: dup_line("tight", "  y:", "  x: [-5, 5]"), "arena.x", r"duplicate key 'x'"),
    ("dup-scenery-seed-flat", lambda: dup_line("flat", "  seed:", "  seed: 3"), "scenery.seed",
     r"duplicate key 'seed'"),
    ("dup-start-key-tight", lambda: dup_line("tight", "  yaw_deg: 0", "  yaw_deg: 10"), "start.yaw_deg",
     r"duplicate key 'yaw_deg'"),
]


def check_config_error(path: Path, field: str, pattern: str) -> None:
    err = expect(ConfigError, lambda: load_track(path), re.escape(str(path)), re.escape(f"'{field}'"), pattern)
    assert err.field == field
    assert err.source == str(path)


@pytest.mark.parametrize("base,mutate,field,pattern", [c[1:] for c in DATA_CASES], ids=[c[0] for c in DATA_CASES])
def test_mutated_track_is_a_config_error(tmp_path, base, mutate, field, pattern):
    data = track_data(base)
    mutate(data)
    path = tmp_path / f"{base}_bad.yaml"
    path.write_text(yaml.safe_dump(data))
    check_config_error(path, field, pattern)


@pytest.mark.parametrize("make,field,pattern", [c[1:] for c in RAW_CASES], ids=[c[0] for c in RAW_CASES])
def test_malformed_track_file_is_a_config_error(tmp_path, make, field, pattern):
    path = tmp_path / "mine.yaml"
    path.write_bytes(make())
    check_config_error(path, field, pattern)


def test_unreadable_track_paths_are_config_errors(tmp_path):
    expect(ConfigError, lambda: load_track(tmp_path / "nope.yaml"), r"nope\.yaml: field '<file>': expected an "
                                                                   r"existing YAML file")
    d = tmp_path / "dir.yaml"
    d.mkdir()
    expect(ConfigError, lambda: load_track(d), r"dir\.yaml: field '<file>': expected a readable YAML file")


def test_duplicate_keys_are_refused_by_every_config_file(tmp_path):
    # load_yaml is shared by every config file, e.g. a WorldConfig.
    p = tmp_path / "world.yaml"
    p.write_text("physics_hz: 500\nquadrotor:\n  mass: 1.0\n  mass: 2.0\ncamera: null\n")
    err = expect(ConfigError, lambda: from_mapping(WorldConfig, load_yaml(p), str(p)),
                 r"world\.yaml: field 'quadrotor\.mass'",
                 r"duplicate key 'mass' at line 4 column 3, first at line 3 column 3\)$")
    assert err.field == "quadrotor.mass"


# ------------------------------------------------------------------ good controls


@pytest.mark.parametrize("name", ["flat", "tight"])
def test_shipped_tracks_load_and_pass_the_new_checks(name):
    t = load_track(name)
    spec = t.spec
    assert t.n_gates == {"flat": 10, "tight": 7}[name]
    for i in range(t.n_gates):
        for j in range(i + 1, t.n_gates):
            assert not frames_overlap(spec.gates[i], spec.gates[j], spec.frame_width), (i, j)
    assert min(distance_to_frame(g, spec.frame_width, spec.start.position) for g in spec.gates) > 3.0


def test_flat_centre_gates_are_clear_and_the_overlap_rule_is_tight(tmp_path):
    # The figure-eight's centre gates at (±1.3, ±1.3) are clear; their outer-half-diagonal
    # circles overlap (2.6 m apart, 2 x 2.05 m), so a centre-distance rule would reject them.
    # Moved to ±1.1 they still clear (bar ends 0.06 m apart), at ±1.05 their bars intersect.
    for c, ok in ((1.3, True), (1.1, True), (1.05, False)):
        data = track_data("flat")
        move_centre_gates(c)(data)
        path = tmp_path / f"flat_{c}.yaml"
        path.write_text(yaml.safe_dump(data))
        if ok:
            assert load_track(path).n_gates == 10
        else:
            check_config_error(path, "gates[4].position", r"does not overlap the frame of gates\[0\]")


def test_good_variants_still_load(tmp_path):
    cases = {
        "bom.yaml": b"\xef\xbb\xbf" + track_text("tight").encode(),  # UTF-8 with a byte-order mark
        "merge.yaml": (track_text("flat") + "defaults: &d {seed: 2, props: 3}\n").encode(),
    }
    for name, raw in cases.items():
        (tmp_path / name).write_bytes(raw)
    assert load_track(tmp_path / "bom.yaml").n_gates == 7
    # An anchor with a merge key may be overridden (a YAML feature, not a duplicate key).
    assert load_yaml(tmp_path / "merge.yaml")["defaults"] == {"seed": 2, "props": 3}
    p = tmp_path / "merged.yaml"
    p.write_text("base: &b {x: 1, y: 2}\nother:\n  <<: *b\n  x: 3\n")
    assert load_yaml(p)["other"] == {"x": 3, "y": 2}
    # A start 0.1 m beyond the drone's radius from a bar, a gate yawed -360, seed 2**32 - 1: fine.
    data = track_data("tight")
    start_near_bar(0, (0.0, -(1.35 + 0.1 + DRONE_RADIUS + 0.1), 0.0))(data)
    data["gates"][1]["yaw_deg"] = -360
    data["scenery"]["seed"] = 2**32 - 1
    p = tmp_path / "edge.yaml"
    p.write_text(yaml.safe_dump(data))
    assert load_track(p).n_gates == 7


# ------------------------------------------------------------------ the geometry behind the checks


def test_frame_bars_are_the_gate_urdf_collision_boxes():
    for size, bar in ((2.5, 0.2), (2.0, 0.2), (1.0, 0.35)):
        root = ET.fromstring(gate_urdf(size, bar))
        boxes = sorted(
            (tuple(float(v) for v in c.find("origin").get("xyz").split()),
             tuple(float(v) / 2 for v in c.find("geometry/box").get("size").split()))
            for c in root.iter("collision"))
        ours = sorted((tuple(c), tuple(h)) for c, h in frame_bars(size, bar))
        assert len(boxes) == len(ours) == 4
        np.testing.assert_allclose(np.array(boxes), np.array(ours), atol=1e-5)


def test_overlap_and_start_clearance_agree_with_pybullet():
    rng = np.random.default_rng(3)
    client = pb.connect(pb.DIRECT)
    try:
        def body(g, bar):
            orn = pb.getQuaternionFromEuler([0, 0, math.radians(g.yaw_deg)])
            return pb.loadURDF(str(gate_urdf_file(g.size, bar)), list(g.position), orn, useFixedBase=True,
                               physicsClientId=client)

        bar = 0.2
        a = GateSpec((0.0, 0.0, 3.0), 0.0, 2.5)
        ba = body(a, bar)
        hits = 0
        for _ in range(150):
            b = GateSpec(tuple((rng.uniform(-3, 3, 3) * [1, 1, 0.8] + [0, 0, 3]).tolist()),
                         float(rng.uniform(-180, 180)), float(rng.uniform(1.0, 3.0)))
            bb = body(b, bar)
            pts = pb.getClosestPoints(ba, bb, 0.0, physicsClientId=client)
            if any(p[8] < -1e-3 for p in pts):  # the bars interpenetrate
                hits += 1
                assert frames_overlap(a, b, bar) and frames_overlap(b, a, bar), b
            pb.removeBody(bb, physicsClientId=client)
        assert hits > 10  # the sample did exercise intersecting frames
        # distance_to_frame is the distance to the bars PyBullet collides with.
        probe = pb.createMultiBody(0, pb.createCollisionShape(pb.GEOM_SPHERE, radius=1e-3, physicsClientId=client),
                                   basePosition=[0, 0, 0], physicsClientId=client)
        for _ in range(60):
            p = rng.uniform(-2.0, 2.0, 3) + [0, 0, 3]
            pb.resetBasePositionAndOrientation(probe, p.tolist(), [0, 0, 0, 1], physicsClientId=client)
            pts = pb.getClosestPoints(ba, probe, 5.0, physicsClientId=client)
            ours = distance_to_frame(a, bar, p)
            if ours > 0.01:
                assert min(q[8] for q in pts) + 1e-3 == pytest.approx(ours, abs=2e-3), p
    finally:
        pb.disconnect(client)


# ================================================================== quadrotor configs

QUAD_CASES = [
    ({"yaw_torque_coeff": 0.0}, "yaw_torque_coeff", r"a coefficient > 0 m .*singular"),
    ({"yaw_torque_coeff": -0.016}, "yaw_torque_coeff", r"a coefficient > 0 m"),
    ({"yaw_torque_coeff": 1e-9}, "yaw_torque_coeff", r"well conditioned \(condition number 1e\+09 > 1e\+06\)"),
    ({"yaw_torque_coeff": float("nan")}, "yaw_torque_coeff", r"a finite number"),
    ({"yaw_torque_coeff": float("inf")}, "yaw_torque_coeff", r"a finite number"),
    ({"arm_length": 0.0}, "arm_length", r"a positive number"),
    ({"arm_length": -0.17}, "arm_length", r"a positive number"),
    ({"arm_length": 1e-9}, "arm_length", r"well conditioned"),
    ({"arm_length": 1e7}, "arm_length", r"well conditioned"),
    ({"mass": 0.0}, "mass", r"a positive number"),
    ({"mass": -1.0}, "mass", r"a positive number"),
    ({"mass": float("inf")}, "mass", r"a finite number"),
    ({"inertia": (0.0, 0.0021, 0.0043)}, "inertia", r"three positive moments of inertia"),
    ({"inertia": (0.0025, float("nan"), 0.0043)}, "inertia", r"three finite numbers"),
    ({"inertia": (0.0025, 0.0021)}, "inertia", r"three finite numbers"),
    ({"motor_tau": -0.01}, "motor_tau", r"a time constant >= 0 s"),
    ({"motor_tau": float("inf")}, "motor_tau", r"a finite number"),
    ({"max_thrust": float("inf")}, "max_thrust", r"a finite number"),
    ({"max_thrust": "21.7"}, "max_thrust", r"a finite number"),
    ({"max_thrust": 5.0}, "max_thrust", r"more than the weight"),
    ({"max_rate": 0.0}, "max_rate", r"a positive number"),
    ({"rate_gain": (0.0, 25.0, 12.0)}, "rate_gain", r"three positive gains"),
    ({"linear_drag": (-1.0, 0.0, 0.0)}, "linear_drag", r"three drag coefficients >= 0"),
]


@pytest.mark.parametrize("kwargs,field,pattern", QUAD_CASES, ids=[f"{c[1]}={list(c[0].values())[0]}"
                                                                  for c in QUAD_CASES])
def test_bad_quadrotor_config_is_refused_before_the_world_is_built(kwargs, field, pattern):
    err = expect(ConfigError, lambda: World("flat", WorldConfig(quadrotor=QuadrotorConfig(**kwargs), camera=None)),
                 r"<WorldConfig>", re.escape(f"'quadrotor.{field}'"), pattern)
    assert err.field == f"quadrotor.{field}"


def test_singular_quadrotor_in_a_yaml_file_names_file_and_field(tmp_path):
    p = tmp_path / "quad.yaml"
    p.write_text("quadrotor:\n  yaw_torque_coeff: 0\ncamera: null\n")
    expect(ConfigError, lambda: from_mapping(WorldConfig, load_yaml(p), str(p)), re.escape(str(p)),
           r"field 'quadrotor\.yaw_torque_coeff': expected a coefficient > 0 m")


# ================================================================== world commands and states


@pytest.fixture(scope="module")
def world():
    track = load_track("flat")
    track.spec.scenery.props = 0
    w = World(track, WorldConfig(camera=None))
    yield w
    w.close()


NAN, INF = float("nan"), float("inf")

COMMAND_CASES = [
    ([GRAVITY, 0.0, NAN, 0.0], r"^command\[2\]: expected a finite number, got nan$"),
    ([NAN, 0.0, 0.0, 0.0], r"^command\[0\]: expected a finite number, got nan$"),
    ([INF, 0.0, 0.0, 0.0], r"^command\[0\]: expected a finite number, got inf$"),
    ([GRAVITY, 0.0, 0.0, -INF], r"^command\[3\]: expected a finite number, got -inf$"),
    ([GRAVITY, 0.0, 0.0], r"^command: expected 4 finite numbers .* got shape \(3,\)$"),
    ([[GRAVITY, 0.0, 0.0, 0.0]], r"^command: expected 4 finite numbers .* got shape \(1, 4\)$"),
    ("hover", r"^command: expected 4 finite numbers"),
    ([GRAVITY, None, 0.0, 0.0], r"^command\[1\]: expected a finite number, got nan$"),  # numpy: None -> nan
    ([GRAVITY, "up", 0.0, 0.0], r"^command: expected 4 finite numbers .* got \[9\.81, 'up', 0\.0, 0\.0\]$"),
]


@pytest.mark.parametrize("command,pattern", COMMAND_CASES, ids=[f"cmd{i}" for i in range(len(COMMAND_CASES))])
def test_bad_command_is_a_value_error_and_leaves_the_world_as_it_was(world, command, pattern):
    world.reset(QuadState.hover([10.0, 0.0, 2.0]))
    before = world.state().as_array()
    t = world.t
    expect(ValueError, lambda: world.step(command, 5), pattern)
    np.testing.assert_array_equal(world.state().as_array(), before)
    assert world.t == t and world.collision is None


@pytest.mark.parametrize("n_steps", [-1, 2.5, "10", 10**12, 1_000_001])
def test_bad_n_steps_is_a_value_error(world, n_steps):
    world.reset(QuadState.hover([10.0, 0.0, 2.0]))
    expect(ValueError, lambda: world.step([GRAVITY, 0, 0, 0], n_steps),
           r"^n_steps: expected an integer in \[0, 1000000\]")


def hover_with(**changes) -> QuadState:
    s = QuadState.hover([10.0, 0.0, 2.0])
    for k, v in changes.items():
        setattr(s, k, np.asarray(v, dtype=float) if not isinstance(v, str) else v)
    return s


STATE_CASES = [
    (hover_with(p=[NAN, 0.0, 2.0]), 0.0, r"^state\.p\[0\]: expected a finite number, got nan$"),
    (hover_with(p=[10.0, 0.0, INF]), 0.0, r"^state\.p\[2\]: expected a finite number, got inf$"),
    (hover_with(q=[0.0, 0.0, 0.0, 0.0]), 0.0, r"^state\.q: expected a non-zero quaternion \(w, x, y, z\)"),
    (hover_with(q=[1.0, NAN, 0.0, 0.0]), 0.0, r"^state\.q\[1\]: expected a finite number, got nan$"),
    (hover_with(q=[1.0, 0.0, 0.0]), 0.0, r"^state\.q: expected 4 numbers \(a quaternion \(w, x, y, z\)\), "
                                         r"got shape \(3,\)$"),
    (hover_with(v=[0.0, -INF, 0.0]), 0.0, r"^state\.v\[1\]: expected a finite number, got -inf$"),
    (hover_with(omega=[0.0, 0.0, NAN]), 0.0, r"^state\.omega\[2\]: expected a finite number, got nan$"),
    (hover_with(omega="spin"), 0.0, r"^state\.omega: expected 3 numbers \(a body rate in rad/s\), got 'spin'$"),
    (QuadState.hover([10.0, 0.0, 2.0]), NAN, r"^t: expected a finite time within ±1e\+06 s .*, got nan$"),
    (QuadState.hover([10.0, 0.0, 2.0]), INF, r"^t: expected a finite time within ±1e\+06 s .*, got inf$"),
    (QuadState.hover([10.0, 0.0, 2.0]), 1e308, r"^t: expected a finite time within ±1e\+06 s .*, got 1e\+308$"),
]


@pytest.mark.parametrize("state,t,pattern", STATE_CASES, ids=[f"state{i}" for i in range(len(STATE_CASES))])
@pytest.mark.parametrize("how", ["reset", "teleport"])
def test_bad_state_or_time_is_a_value_error(world, state, t, pattern, how):
    world.reset(QuadState.hover([10.0, 0.0, 2.0]))
    before = world.state().as_array()
    fn = (lambda: world.reset(state, t)) if how == "reset" else (lambda: world.teleport(state, t))
    expect(ValueError, fn, pattern)
    np.testing.assert_array_equal(world.state().as_array(), before)


def test_state_array_of_the_wrong_length_and_a_non_state_are_refused(world):
    expect(ValueError, lambda: QuadState.from_array(np.zeros(12)), r"^state: expected 13 numbers .* shape \(12,\)$")
    expect(TypeError, lambda: world.reset(np.zeros(13)), r"^state: expected a QuadState, got ndarray$")


def test_valid_commands_and_states_still_fly(world):
    s = world.reset(QuadState.hover([10.0, 0.0, 2.0]))
    info = world.step([GRAVITY, 0.0, 0.0, 0.0], 50)
    assert info.collision is None and abs(world.state().p[2] - 2.0) < 0.01
    assert world.t == pytest.approx(0.1)
    # A finite command beyond the drone's range is clipped by the controller, not refused.
    assert world.step([1e300, 1e300, -1e300, 0.0], 5).collision is None
    # A non-unit quaternion is normalised.
    s = world.reset(QuadState(np.array([10.0, 0.0, 2.0]), 2 * quat_from_yaw(0.3), np.zeros(3), np.zeros(3)))
    np.testing.assert_allclose(s.q, quat_from_yaw(0.3), atol=1e-9)
    info = world.teleport(QuadState.hover([10.5, 0.0, 2.0]), 1.0)
    assert world.t == 1.0 and info.collision is None


# ================================================================== gymnasium actions


@pytest.fixture(scope="module")
def env():
    e = RaceEnv(track="flat", camera=False, start_noise_pos=0.0, start_noise_vel=0.0)
    yield e
    e.close()


ACTION_CASES = [
    ([GRAVITY, NAN, 0.0, 0.0], r"^action\[1\]: expected a finite number .*NaN and inf are refused.*got nan$"),
    ([INF, 0.0, 0.0, 0.0], r"^action\[0\]: expected a finite number .*got inf$"),
    ([GRAVITY, 0.0, 0.0, -INF], r"^action\[3\]: expected a finite number .*got -inf$"),
    ([GRAVITY, 0.0], r"^action: expected 4 finite numbers .* got shape \(2,\)$"),
    (np.zeros((2, 4)), r"^action: expected 4 finite numbers .* got shape \(2, 4\)$"),
    ("up", r"^action: expected 4 finite numbers .* got 'up'$"),
]


@pytest.mark.parametrize("action,pattern", ACTION_CASES, ids=[f"action{i}" for i in range(len(ACTION_CASES))])
def test_non_finite_or_malformed_action_is_a_value_error(env, action, pattern):
    env.reset(seed=0)
    before = env.world.state().as_array()
    expect(ValueError, lambda: env.step(action), pattern)
    np.testing.assert_array_equal(env.world.state().as_array(), before)


def test_out_of_range_action_is_clipped_to_the_box(env):
    box = env.action_space
    assert "clipped" in box.description and "ValueError" in box.description
    wild = np.array([1e6, 50.0, -50.0, 1e30])
    clipped = np.clip(wild, box.low, box.high)
    assert not box.contains(wild.astype(np.float32)) and box.contains(clipped.astype(np.float32))
    runs = []
    for a in (wild, clipped):
        env.reset(seed=0)
        for _ in range(3):
            obs, *_ = env.step(a)
        runs.append(obs["state"])
    np.testing.assert_array_equal(runs[0], runs[1])
    env.reset(seed=0)
    obs, reward, terminated, truncated, info = env.step(np.array([GRAVITY, 0.0, 0.0, 0.0]))
    assert not terminated and info["collision"] is None  # a valid action works


@pytest.mark.parametrize("kwargs,pattern", [
    ({"control_hz": 0.0}, r"^control_hz: expected a rate in \(0, physics_hz = 500.0\] Hz, got 0.0$"),
    ({"control_hz": NAN}, r"^control_hz: expected a rate"),
    ({"control_hz": 1000.0}, r"^control_hz: expected a rate"),
    ({"max_seconds": 0.0}, r"^max_seconds: expected None or a time limit > 0 s"),
    ({"start_noise_pos": -0.1}, r"^start_noise_pos: expected a finite noise amplitude >= 0 m"),
    ({"start_noise_vel": INF}, r"^start_noise_vel: expected a finite noise amplitude >= 0 m/s"),
])
def test_bad_env_arguments_are_value_errors(kwargs, pattern):
    expect(ValueError, lambda: RaceEnv(track="flat", camera=False, **kwargs), pattern)


def test_bad_reset_state_names_the_option(env):
    bad = np.r_[[NAN, 0.0, 2.0], quat_from_yaw(0.0), np.zeros(6)]
    expect(ValueError, lambda: env.reset(seed=0, options={"state": bad}),
           r"^options\['state'\]\.p\[0\]: expected a finite number, got nan$")
    expect(ValueError, lambda: env.reset(seed=0, options={"state": np.zeros(12)}),
           r"^options\['state'\]: expected 13 numbers")
    good = np.r_[[10.0, 0.0, 2.0], quat_from_yaw(0.0), np.zeros(6)]
    obs, _ = env.reset(seed=0, options={"state": good})
    np.testing.assert_allclose(obs["state"], good, atol=1e-9)


# ================================================================== checkpoint files


@pytest.fixture(scope="module")
def good_checkpoint():
    net = AttentionNet(AttentionNetConfig(input_size=(60, 80)), generator=torch.Generator().manual_seed(0))
    return make_checkpoint(net, epoch=1)


def save(obj):
    def write(path, good):
        torch.save(obj(good) if callable(obj) else obj, path)
    return write


def raw(data):
    def write(path, good):
        path.write_bytes(data if isinstance(data, bytes) else data(good))
    return write


def truncated(path, good):
    torch.save(good, path)
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])


def tail_cut(path, good):
    torch.save(good, path)
    data = path.read_bytes()
    path.write_bytes(data[:-64])


EXPECT = r"expected a bulletrace attention checkpoint \(\.pt\)"

# (id, writer(path, good checkpoint) or None for no file, exception type, regex after the file name)
CKPT_CASES = [
    ("empty", raw(b""), CheckpointError, EXPECT + r"; the file is empty$"),
    ("random-bytes", raw(np.random.default_rng(1).integers(0, 256, 5000, dtype=np.uint8).tobytes()),
     CheckpointError, EXPECT + r"; it is not a torch file"),
    ("text", raw(b"epoch: 3\nlr: 0.001\n"), CheckpointError, EXPECT + r"; it is not a torch file"),
    ("yaml-track", raw((WORLDS_DIR / "flat.yaml").read_bytes()), CheckpointError, EXPECT + r"; it is not a torch"),
    ("truncated-half", truncated, CheckpointError, EXPECT + r"; it is not a torch file.*truncated checkpoint\?"),
    ("truncated-tail", tail_cut, CheckpointError, EXPECT + r"; it is not a torch file"),
    ("foreign-dict", save({"a": 1}), KeyError,
     EXPECT + r"; it has no 'kind' field, so it is not a bulletrace checkpoint .*\['a'\]"),
    ("wrong-kind", save(lambda g: {**g, "kind": "dda"}), CheckpointError,
     EXPECT + r"; its kind is 'dda', not 'attention_net'$"),
    ("a-tensor", save(torch.zeros(3)), CheckpointError, EXPECT + r"; it holds a Tensor, not a checkpoint dict$"),
    ("a-list", save([1, 2, 3]), CheckpointError, EXPECT + r"; it holds a list"),
    ("numpy-inside", save(lambda g: {**g, "mean_map": np.zeros((3, 4))}), CheckpointError,
     EXPECT + r"; it is a torch file holding Python objects other than tensors and plain types"),
    ("no-state-dict", save(lambda g: {k: v for k, v in g.items() if k != "state_dict"}), KeyError,
     EXPECT + r"; the attention-net checkpoint lacks the 'state_dict' field$"),
    ("state-dict-list", save(lambda g: {**g, "state_dict": [1, 2]}), CheckpointError,
     EXPECT + r"; its 'state_dict' is not a dict of parameter names to tensors$"),
    ("state-dict-strings", save(lambda g: {**g, "state_dict": {**g["state_dict"], "head.bias": "zero"}}),
     CheckpointError, EXPECT + r"; its 'state_dict' is not a dict"),
    ("model-config-string", save(lambda g: {**g, "model_config": "resnet"}), CheckpointError,
     EXPECT + r"; its 'model_config' is a str, not a dict$"),
    ("future-format", save(lambda g: {**g, "format_version": 99}), CheckpointError,
     EXPECT + r"; its format_version is 99; this bulletrace reads formats 1 to 1"),
    ("missing-file", None, FileNotFoundError, EXPECT + r"; no such file$"),
]

LOADERS = {"load_checkpoint": load_checkpoint, "model_from_checkpoint": model_from_checkpoint,
           "AttentionEncoder.from_checkpoint": AttentionEncoder.from_checkpoint}


@pytest.mark.parametrize("writer,exc,pattern", [c[1:] for c in CKPT_CASES], ids=[c[0] for c in CKPT_CASES])
@pytest.mark.parametrize("loader", list(LOADERS))
def test_corrupt_checkpoint_is_one_clear_error(tmp_path, good_checkpoint, loader, writer, exc, pattern):
    path = tmp_path / "model.pt"
    if writer is not None:
        writer(path, good_checkpoint)
    err = expect(exc, lambda: LOADERS[loader](path), "^" + re.escape(str(path)) + ": " + pattern)
    assert isinstance(err, CheckpointError) and isinstance(err, ValueError)
    assert err.source == str(path)
    assert "weights_only=False" not in str(err)  # never advise unpickling an untrusted file


def test_checkpoint_errors_for_model_dicts_and_directories(tmp_path, good_checkpoint):
    expect(CheckpointError, lambda: load_checkpoint(tmp_path), "^" + re.escape(str(tmp_path)) + ": " + EXPECT
           + r"; it is a directory$")
    bad_size = {**good_checkpoint, "model_config": {**good_checkpoint["model_config"], "input_size": [0, 80]}}
    bad_size["sha256"] = weights_sha256(bad_size)  # a consistent file with a bad config, not a damaged one
    torch.save(bad_size, tmp_path / "zero.pt")
    expect(ConfigError, lambda: model_from_checkpoint(tmp_path / "zero.pt"),
           re.escape(str(tmp_path / "zero.pt")) + r": field 'model_config\.input_size': expected two positive sizes")
    shapes = {**good_checkpoint, "state_dict": {**good_checkpoint["state_dict"], "head.weight": torch.zeros(2, 2)}}
    shapes["sha256"] = weights_sha256(shapes)
    expect(CheckpointError, lambda: model_from_checkpoint(shapes), r"^<checkpoint>: " + EXPECT
           + r"; its state dict shapes do not fit AttentionNet: head\.weight")


def test_good_checkpoints_still_load(tmp_path, good_checkpoint):
    path = tmp_path / "good.pt"
    torch.save(good_checkpoint, path)
    assert load_checkpoint(path)["epoch"] == 1
    assert model_from_checkpoint(path).config.input_size == (60, 80)
    enc = AttentionEncoder.from_checkpoint(path)
    assert enc(np.zeros((1, 60, 80, 3), np.uint8)).shape == (1, 475)
    # Stored with weights_only in mind: plain types and tensors only.
    assert torch.load(path, weights_only=True)["kind"] == "attention_net"
    # A checkpoint without format_version (older files) is still read.
    old = {k: v for k, v in good_checkpoint.items() if k != "format_version"}
    torch.save(old, tmp_path / "old.pt")
    assert model_from_checkpoint(tmp_path / "old.pt").config.input_size == (60, 80)
