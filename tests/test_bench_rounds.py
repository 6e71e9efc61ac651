"""The round-split table (``bulletrace bench --rounds``) reads DAgger logs' times; foreign folders are refused."""

from __future__ import annotations

import json

import pytest
from helpers import tool as load_tool

from bulletrace.bench.rounds import format_round_split, round_split
from bulletrace.commands import cli

pytestmark = pytest.mark.unit


def _log(folder, rounds):
    folder.mkdir()
    (folder / "log.json").write_text(json.dumps({"rounds": rounds}))
    return folder


def test_rounds_per_hour_and_parts_come_from_the_log(tmp_path):
    parts = {"render": 30.0, "front_end": 40.0, "policy": 10.0, "expert": 15.0, "physics": 5.0}
    run = _log(tmp_path / "attention", [{"round": 0, "fly_s": 90.0, "train_s": 30.0, "fly_parts_s": parts},
                                        {"round": 1, "fly_s": 60.0, "train_s": 12.0}])
    split = round_split([run])
    r0, r1 = split["attention"]
    assert r0["round_s"] == pytest.approx(120.0) and r0["rounds_per_hour"] == pytest.approx(30.0, rel=1e-12)
    assert r0["parts_worker_s"] == parts
    assert r1["rounds_per_hour"] == pytest.approx(50.0, rel=1e-12) and r1["parts_worker_s"] is None
    table = format_round_split(split).splitlines()
    assert len(table) == 3 and table[1].startswith("attention | 0 | 90.0 | 30.0 | 30.0 | 30.0 | 40.0")
    assert table[2] == "attention | 1 | 60.0 | 12.0 | 50.0 | " + " | ".join(["–"] * 5)


def test_a_folder_without_a_timed_round_is_one_line(tmp_path, capsys):
    run = _log(tmp_path / "old", [{"round": 0, "rollouts": 30}])
    with pytest.raises(ValueError, match="old/log.json: no timed round"):
        round_split([run])
    mod = load_tool("bench")
    assert cli.run(mod.main, mod.build_parser(), ["--rounds", str(run)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "no timed round" in err, err
