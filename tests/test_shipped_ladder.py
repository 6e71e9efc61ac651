"""The shipped ladder rung (models/ladder_line_gate10.pt) flies a held-out lap: the line teacher's
lesson learnt from the next gate's noisy centre alone (no position), in closed loop."""

import pytest

from bulletrace.evaluation.protocol import EvalConfig, evaluate


@pytest.mark.integration
def test_ladder_rung_flies_a_test_lap(tmp_path):
    cfg = EvalConfig(laps=["test_03"], repetitions=1, seed=11)
    summary = evaluate("models/ladder_line_gate10.pt", cfg, tmp_path / "eval", workers=1, progress=False)
    assert summary["test"]["gates_mean"] >= 9  # of 10: all of them when it flies as it did here (10/10)
