"""Hardware run folders: a capture or an imported log written in the run-folder contract (docs/design.md).

    RUN/meta.json          source "hardware", where the data came from, every fault seen
    RUN/trace.csv          time_s,reference_rad,target_rad,step_index,encoder_rad,angle_rad,rate_rad_s,command
                           (what the rig does not measure, the true angle and rate, is left empty)
    RUN/profile.csv        the 10 ms table, when the profile is known
    RUN/telemetry.csv      a capture's decoded frames, field by field (captures only)
    RUN/mav0/imu0/data.csv, raw.csv, sensor.yaml   the MAX21100's samples, EuRoC layout

Written into a temporary sibling and renamed when complete (twin.output.atomic_dir).

meta.json names the run's time base (twin/runfolder/runs.py): a capture's is the device's
cycle counter (``capture.clock.time_base: "device_cycles"``, twin.capture), an
imported log's a foreign clock (``time_base: "foreign"``, twin.import_log).
"""

from __future__ import annotations

import dataclasses
import math
import shutil
from pathlib import Path
from typing import Any

import numpy as np

from twin.sensor import imu_config

from twin.runfolder import euroc
from twin.runfolder import csvio
from twin.output import atomic_dir, atomic_file
from twin.runfolder.runs import TRACE_COLUMNS

IMU_DIR = Path("mav0/imu0")


@dataclasses.dataclass(frozen=True)
class ImuLog:
    """IMU samples of a hardware run.

    Attributes
    ----------
    timestamps_ns : array (M,) of int64
        Sample times on the run's time base.
    si : array (M, 6)
        Gyro x, y, z [rad/s] then accelerometer x, y, z [m/s^2], frame S.
    raw : array (M, 6) of int or None
        The register counts, when the log has them.
    params : ImuParams
        Settings (range, ODR, bandwidth) for sensor.yaml.
    T_BS : array (4, 4)
        The sensor's pose on the rotor.
    """

    timestamps_ns: np.ndarray
    si: np.ndarray
    raw: np.ndarray | None
    params: imu_config.ImuParams
    T_BS: np.ndarray


def encoder_rad(counts: np.ndarray, bits: int = 14) -> np.ndarray:
    """Encoder counts as the controller sees them: signed angle in [-pi, pi) (twin.rig.encoder.Encoder.read)."""
    n = 1 << bits
    c = np.asarray(counts, dtype=np.int64) % n
    return np.where(c >= n // 2, c - n, c) * (2.0 * math.pi / n)


def nominal_T_BS(axis: str, mount_path: str | Path | None = None) -> np.ndarray:
    """The IMU's pose on the rotor for the nominal mount (mount.toml), from the MJCF."""
    from twin.rig import plant
    from twin.sensor import groundtruth

    return groundtruth.hinge_frame(plant.build_model(axis, mount=plant.load_mount(mount_path)))["T_BS"]


def write_hardware_run(out_dir: str | Path, meta: dict[str, Any], trace: dict[str, np.ndarray],
                       profile_columns: dict[str, np.ndarray] | None = None,
                       telemetry: dict[str, np.ndarray] | None = None, imu_log: ImuLog | None = None,
                       copy_files: dict[str, Path] | None = None) -> Path:
    """Write a complete hardware run folder atomically.

    Parameters
    ----------
    out_dir : path
        The run folder (replaced if it exists, only once the new one is complete).
    meta : dict
        meta.json's content.
    trace : dict of arrays
        Any of TRACE_COLUMNS (time_s required); a missing column is written empty.
    profile_columns : dict, optional
        profile.csv's columns, when the profile is known.
    telemetry : dict, optional
        telemetry.csv's columns.
    imu_log : ImuLog, optional
        The mav0/imu0 files.
    copy_files : dict name -> path, optional
        Files copied into the folder under that name (the raw capture).
    """
    n = len(trace["time_s"])
    cols = {}
    for name in TRACE_COLUMNS:
        v = trace.get(name)
        cols[name] = np.full(n, np.nan) if v is None else np.asarray(v, dtype=float)
    with atomic_dir(out_dir) as tmp:
        csvio.write_columns(tmp / "trace.csv", cols)
        if profile_columns is not None:
            csvio.write_columns(tmp / "profile.csv", profile_columns)
        if telemetry is not None:
            csvio.write_columns(tmp / "telemetry.csv", telemetry)
        if imu_log is not None:
            (tmp / IMU_DIR).mkdir(parents=True)
            ts = np.asarray(imu_log.timestamps_ns, dtype=np.int64)
            csvio.write_headed(tmp / IMU_DIR / "data.csv", euroc.EUROC_IMU_HEADER, [ts, *np.asarray(imu_log.si, float).T])
            if imu_log.raw is not None:
                csvio.write_headed(tmp / IMU_DIR / "raw.csv", euroc.RAW_HEADER, [ts, *np.asarray(imu_log.raw).T.astype(np.int64)])
            with atomic_file(tmp / IMU_DIR / "sensor.yaml") as f:
                f.write(euroc.sensor_yaml(imu_log.params, imu_log.T_BS,
                                        comment="MAX21100 on the rig (hardware run; noise figures are the model's, not measured)"))
        for name, src in (copy_files or {}).items():
            shutil.copyfile(src, tmp / name)
        csvio.write_json(tmp / "meta.json", meta)
    return Path(out_dir)
