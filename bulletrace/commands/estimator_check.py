"""Estimator check: simulated IMU + pose sensors along reference laps, the error-state EKF on them.

Prints RMS errors (position m, attitude deg, velocity m/s) and the cost per IMU and per pose
update on one core (process time; run with OMP_NUM_THREADS=1), and writes the report as JSON.
"""

import json
from pathlib import Path

from bulletrace.apps import cli
from bulletrace.config import from_mapping
from bulletrace.evaluation.estimator_check import check_laps, table
from bulletrace.sim.estimation import EstimatorConfig
from bulletrace.sim.sensors import SensorConfig, load_sensor_config
from bulletrace.trajectory import LAPS_DIR


def build_parser():
    ap = cli.parser(__doc__)
    ap.add_argument("--laps", nargs="*", default=[str(LAPS_DIR / "flat" / "test_00.csv")],
                    help="reference lap CSV files")
    ap.add_argument("--sensors", type=cli.existing_file, default=None,
                    help="sensor config YAML ({imu: {...}, pose: {...}}); default: the built-in defaults")
    ap.add_argument("--seed", type=cli.seed, default=0, help="sensor noise seed of the first lap (+i for lap i)")
    ap.add_argument("--settle", type=cli.nonneg_float, default=0.0, help="s at the start left out of the RMS")
    ap.add_argument("--out", type=cli.out_file, default="runs/estimator_check.json", help="JSON report")
    return ap


def main(args) -> None:
    sensors = load_sensor_config(args.sensors) if args.sensors else from_mapping(SensorConfig, {})
    report = check_laps(args.laps, sensors, EstimatorConfig.matching(sensors), args.seed, args.settle)
    print(table(report))
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(report, indent=1))
    print(f"report: {out}")


if __name__ == "__main__":
    cli.main_exit(main, build_parser())
