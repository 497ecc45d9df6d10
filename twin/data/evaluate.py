"""The baseline estimators against ground truth, over a dataset's split or one run (`python -m twin.filters evaluate`).

evaluate(DIR) gives, per wave type and estimator, the RMS and maximum angle error [rad].
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from twin.data import filters
from twin.errors import InputError
from twin.runfolder.runs import read_meta


def read_sensor_yaml(path: Path) -> dict[str, float]:
    """The scalar 'key: number' lines of a kalibr sensor.yaml (no YAML library needed for these)."""
    out = {}
    try:
        lines = path.read_text().splitlines()
    except FileNotFoundError:
        raise InputError(f"{path}: no such file") from None
    except (OSError, UnicodeDecodeError) as e:
        raise InputError(f"{path}: cannot read as text ({getattr(e, 'strerror', None) or e})") from None
    for line in lines:
        key, sep, value = line.partition(":")
        if not sep or line.startswith((" ", "#")):
            continue
        try:
            out[key.strip()] = float(value.split("#")[0])
        except ValueError:
            continue
    return out


def _rows_from_parquet(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """mav0's data.csv arrays (timestamp first) from a dataset run's IMU Parquet file."""
    import pyarrow.parquet as pq

    from twin.data.dataset import GROUNDTRUTH_COLUMNS, IMU_COLUMNS

    rows = pq.read_table(path, columns=["timestamp_ns", *IMU_COLUMNS, *GROUNDTRUTH_COLUMNS])
    col = {n: rows.column(n).to_numpy() for n in rows.column_names}
    ts = col["timestamp_ns"].astype(float)
    return (np.column_stack([ts, *(col[n] for n in IMU_COLUMNS)]),
            np.column_stack([ts, *(col[n] for n in GROUNDTRUTH_COLUMNS)]))


def _numbers(path: Path) -> np.ndarray:
    """A EuRoC CSV's rows as numbers (the header is a # comment); a damaged file is one InputError line."""
    try:
        rows = np.loadtxt(path, delimiter=",", comments="#", ndmin=2)
    except (ValueError, UnicodeDecodeError) as e:
        raise InputError(f"{path}: not a EuRoC CSV of numbers ({str(e).splitlines()[0][:120]})") from None
    if rows.shape[1] < 7:
        raise InputError(f"{path}: expected at least 7 columns, got {rows.shape[1]}")
    return rows


def _manifest_runs(manifest: Path) -> list[dict]:
    """The runs a dataset's manifest.json lists, each with the keys evaluate reads."""
    try:
        runs = json.loads(manifest.read_text())["runs"]
        if not isinstance(runs, list) or not all(isinstance(r, dict) and {"folder", "wave", "split"} <= r.keys() for r in runs):
            raise TypeError
    except (OSError, ValueError, KeyError, TypeError):
        raise InputError(f"{manifest}: not a dataset manifest (expected JSON with a 'runs' list, as twin.dataset writes)") from None
    return runs


def load_run(folder: Path, imu_parquet: Path | None = None) -> dict:
    """A run's IMU samples, ground truth and noise figures: from its mav0 CSV files, or from a
    dataset's IMU Parquet file where the run folder has none (a dataset built without --csv)."""
    meta = read_meta(folder)
    imu_csv = folder / "mav0/imu0/data.csv"
    gt_csv = folder / "mav0/state_groundtruth_estimate0/data.csv"
    if imu_parquet is not None and not imu_csv.exists():
        if not imu_parquet.exists():
            raise InputError(f"{imu_parquet}: no such file (the dataset's IMU rows of {folder})")
        imu, gt = _rows_from_parquet(imu_parquet)
    else:
        for f in (imu_csv, gt_csv):
            if not f.exists():
                raise InputError(f"{folder}: no {f.relative_to(folder)} (evaluation needs IMU data and ground truth)")
        imu, gt = _numbers(imu_csv), _numbers(gt_csv)
    if len(imu) < 10 or len(gt) != len(imu):
        raise InputError(f"{folder}: IMU and ground truth must have the same, at least 10, samples")
    y = read_sensor_yaml(folder / "mav0/imu0/sensor.yaml")
    try:
        noise = filters.NoiseFigures(
            rate_hz=y["rate_hz"],
            gyro_noise_density_rad_s_rthz=y["gyroscope_noise_density"],
            gyro_random_walk_rad_s2_rthz=y["gyroscope_random_walk"],
            accel_noise_density_m_s2_rthz=y["accelerometer_noise_density"],
        )
    except KeyError as e:
        raise InputError(f"{folder}/mav0/imu0/sensor.yaml: missing {e.args[0]}") from None
    return {"meta": meta, "imu": imu, "gt": gt, "noise": noise}


def evaluate_run(folder: Path, seed: int = 0, imu_parquet: Path | None = None) -> dict[str, dict[str, float]]:
    """RMS and max |error| [rad] of each estimator on one run."""
    r = load_run(folder, imu_parquet)
    axis = r["meta"]["axis"]
    dt = 1.0 / r["noise"].rate_hz
    truth = filters.true_angle_rad(r["gt"][:, 4:8], axis)
    est = filters.estimate_all(r["imu"][:, 1:4], r["imu"][:, 4:7], axis, dt, r["noise"], seed)
    return {name: {"rms_rad": float(np.sqrt(np.mean((e - truth) ** 2))), "max_rad": float(np.max(np.abs(e - truth)))} for name, e in est.items()}


def dataset_runs(root: Path, split: str) -> list[tuple[Path, str, Path | None]]:
    """(folder, wave, IMU Parquet file or None) of the runs to evaluate: the split of a dataset, or the one run."""
    if (root / "meta.json").exists():
        return [(root, read_meta(root).get("profile", "?"), None)]
    manifest = root / "manifest.json"
    if not manifest.exists():
        raise InputError(f"{root}: neither a run folder (meta.json) nor a dataset (manifest.json)")
    runs = _manifest_runs(manifest)
    chosen = [(root / r["folder"], r["wave"], root / r["imu"] if "imu" in r else None) for r in runs if r["split"] == split]
    if not chosen:
        raise InputError(f"{manifest}: no runs in the '{split}' split")
    return chosen


def evaluate(root: str | Path, split: str = "test", progress=None) -> dict[str, dict[str, dict[str, float]]]:
    """{wave: {estimator: {rms_rad, max_rad, runs}}} over a dataset's split (or one run folder).

    RMS over the runs' RMS errors (root of the mean square), max over their maxima;
    progress(done, total), if given, after each run.
    """
    runs = dataset_runs(Path(root), split)
    by_wave: dict[str, dict[str, list]] = {}
    for i, (folder, wave, imu_parquet) in enumerate(runs, 1):
        res = evaluate_run(folder, seed=i, imu_parquet=imu_parquet)
        for name, m in res.items():
            by_wave.setdefault(wave, {}).setdefault(name, []).append(m)
        if progress is not None:
            progress(i, len(runs))
    table: dict[str, dict[str, dict[str, float]]] = {}
    for wave, per in sorted(by_wave.items()):
        for name in filters.ESTIMATORS:
            ms = per[name]
            table.setdefault(wave, {})[name] = {"rms_rad": float(np.sqrt(np.mean([m["rms_rad"] ** 2 for m in ms]))),
                                                "max_rad": float(max(m["max_rad"] for m in ms)), "runs": len(ms)}
    return table
