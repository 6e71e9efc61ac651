"""The onboard estimator's benchmark (bulletrace bench --only estimator) runs and reports its figures."""

import math

import pytest

from bulletrace.bench.estimator import bench_estimator
from bulletrace.bench.suite import BENCHMARKS

pytestmark = pytest.mark.unit


def test_the_estimator_benchmark_reports_each_figure_with_its_target():
    out = bench_estimator(samples=50, updates=10, repeats=1, flight=False)
    for key in ("estimator_us_per_imu_sample", "estimator_us_per_gate_update"):
        assert math.isfinite(out[key]) and out[key] > 0, out
    assert out["targets"] == {"us_per_imu_sample": 20.0, "ms_per_frame": 5.0, "onboard_flight_x_realtime": 2.0}
    assert BENCHMARKS["estimator"] is bench_estimator
