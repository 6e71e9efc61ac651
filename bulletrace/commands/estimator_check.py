"""Estimator check: simulated IMU + pose sensors along reference laps, the error-state EKF on them.

Prints RMS errors (position m, attitude deg, velocity m/s) and the cost per IMU and per pose
update on one core (process time; run with OMP_NUM_THREADS=1), and writes the report as JSON.
"""

import json
from pathlib import Path

from bulletrace.commands import cli
from bulletrace.config import from_mapping
from bulletrace.estimation.ekf import EstimatorConfig
from bulletrace.evaluation.estimator_check import check_laps, table
from bulletrace.flights.laps import select_laps
from bulletrace.sim.sensors import SensorConfig, load_sensor_config
from bulletrace.trajectory import lap_dir


def build_parser():
    ap = cli.parser(__doc__)
    ap.add_argument("--laps", nargs="*", default=["test_00"],
                    help="lap names or splits of --track (as fly takes them), or reference lap CSV files")
    ap.add_argument("--track", default="flat", help="track name under worlds/ or a YAML path")
    ap.add_argument("--laps-dir", default=None, help="the track's laps folder (default: next to the track file)")
    ap.add_argument("--sensors", type=cli.existing_file, default=None,
                    help="sensor config YAML ({imu: {...}, pose: {...}}); default: the built-in defaults")
    ap.add_argument("--seed", type=cli.seed, default=0, help="sensor noise seed of the first lap (+i for lap i)")
    ap.add_argument("--settle", type=cli.nonneg_float, default=0.0, help="s at the start left out of the RMS")
    ap.add_argument("--out", type=cli.out_file, default="runs/estimator_check.json", help="JSON report")
    return ap


def _lap_files(laps: list[str], track: str, laps_dir: str | None) -> list[str | Path]:
    """CSV files as given; lap names and splits of ``track`` as their files (one error naming the unknown)."""
    files: list[str | Path] = [s for s in laps if s.endswith(".csv") and Path(s).is_file()]
    names = [s for s in laps if s not in files]
    if names:
        folder = lap_dir(track, laps_dir)
        files += [str(folder / Path(e["file"]).name) for e in select_laps(track, names, laps_dir)]
    return files


def main(args) -> None:
    sensors = load_sensor_config(args.sensors) if args.sensors else from_mapping(SensorConfig, {})
    files = _lap_files(args.laps, args.track, args.laps_dir)
    report = check_laps(files, sensors, EstimatorConfig.matching(sensors), args.seed, args.settle)
    print(table(report))
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(report, indent=1))
    print(f"report: {out}")


if __name__ == "__main__":
    cli.main_exit(main, build_parser())
