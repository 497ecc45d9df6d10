"""A run folder as ROS 2 MCAP or as a MATLAB .mat file (docs/exports.md); `python -m twin.export` is its command.

    out, content, counts = export(run_dir, "mcap")        # -> RUN.mcap beside the run folder

Twin runs and hardware run folders alike: what a folder lacks (a hardware
run's ground truth, the IMU of a run without one) is left out of the file,
and the command says so. An existing file is replaced only when it is the one twin wrote
there, byte for byte (twin/output.py); a file of the user's never is.
"""

from __future__ import annotations

import dataclasses
import json
import re
from pathlib import Path
from typing import Any

import numpy as np

from twin.runfolder import layout, rundata
from twin.output import atomic_file, claim_file
from twin.errors import InputError
from twin.params import path_arg

FORMATS = ("mcap", "mat")
SENSOR_YAML = layout.IMU_SENSOR_YAML


@dataclasses.dataclass(frozen=True)
class RunContent:
    """What a run folder holds, on the run's own clock, as the writers take it.

    Attributes
    ----------
    path : Path
        The run folder.
    meta, meta_text : dict, str
        meta.json, parsed and as its text.
    trace : dict of str to np.ndarray
        trace.csv's columns (rundata.TRACE_COLUMNS), NaN where empty; time_s unshifted.
    profile : dict of str to np.ndarray or None
        profile.csv's columns, when there is one.
    imu_timestamp_ns, imu_si, imu_counts : np.ndarray or None
        mav0/imu0: int64 stamps (M,), gyro [rad/s] then accel [m/s^2] in S (M, 6), int16 counts (M, 6) or None without raw.csv.
    gt_timestamp_ns, gt : np.ndarray or None
        The ground truth: int64 stamps (K,) and the CSV's 16 columns after them (p_RS_R, q_RS w first, v_RS_R, b_w, b_a).
    sensor, sensor_text : dict, str or None
        sensor.yaml's numbers (T_BS a 4 x 4 array) and its text.
    """

    path: Path
    meta: dict[str, Any]
    meta_text: str
    trace: dict[str, np.ndarray]
    profile: dict[str, np.ndarray] | None
    imu_timestamp_ns: np.ndarray | None
    imu_si: np.ndarray | None
    imu_counts: np.ndarray | None
    gt_timestamp_ns: np.ndarray | None
    gt: np.ndarray | None
    sensor: dict[str, Any] | None
    sensor_text: str | None
    partial: tuple[str, ...] = ()  # what the folder's files lack (read with allow_partial); the output says so

    def lacks(self) -> list[str]:
        """What the folder does not have, in words (for the command's report)."""
        out = [what for what, have in (("IMU", self.imu_timestamp_ns is not None), ("ground truth", self.gt is not None),
                                       ("raw counts", self.imu_counts is not None or self.imu_timestamp_ns is None),
                                       ("sensor.yaml", self.sensor is not None), ("profile", self.profile is not None)) if not have]
        return out


def parse_sensor_yaml(text: str) -> dict[str, Any]:
    """The numbers of the run folder's sensor.yaml (twin.runfolder.euroc.sensor_yaml writes it): scalars by key, T_BS as 4 x 4."""
    out: dict[str, Any] = {}
    for line in text.splitlines():
        m = re.match(r"^(\w+):\s*([^#\s][^#]*?)\s*(#.*)?$", line)
        if m:
            try:
                out[m.group(1)] = float(m.group(2))
            except ValueError:
                pass
    block = re.search(r"(?ms)^T_BS:.*?data:\s*\[(.*?)\]", text)
    if block:
        out["T_BS"] = np.array([float(v) for v in block.group(1).split(",")]).reshape(4, 4)
    return out


def _sensor(path: Path) -> tuple[dict[str, Any] | None, str | None]:
    f = path / SENSOR_YAML
    if not f.is_file():
        return None, None
    text = f.read_text()
    sensor = parse_sensor_yaml(text)
    missing = [k for k in ("rate_hz", "gyroscope_noise_density", "accelerometer_noise_density", "T_BS") if k not in sensor]
    if missing:
        raise InputError(f"{f}: no {', '.join(missing)}")
    return sensor, text


def read_folder(run_dir: str | Path, allow_partial: bool = False) -> RunContent:
    """Read a run folder for export, stamps as int64 (rundata.read_run checks that it is one, and that its files
    are whole; allow_partial: read as far as they go, RunContent.partial saying what is missing)."""
    checked = rundata.read_run(run_dir, allow_partial)  # InputError when not a run folder, or not whole
    path = checked.path
    again: list[str] | None = [] if allow_partial else None  # the same files read again: read_run noted their cuts
    trace = rundata._read_named(path / "trace.csv", rundata.TRACE_COLUMNS, required=("time_s",), partial=again,
                                whole_columns=checked.source == "twin")
    profile = None
    if (path / "profile.csv").is_file():
        names = rundata._header(path / "profile.csv")
        profile = rundata._csv_columns(path / "profile.csv", {n: "float64" for n in names}, partial=None)[1]
    imu_ts = imu_si = counts = None
    if (path / rundata.IMU_DATA).is_file():
        imu_ts, imu_si = rundata._read_positional(path / rundata.IMU_DATA, 7, partial=again)
        if (path / rundata.IMU_RAW).is_file():
            raw_ts, raw = rundata._read_positional(path / rundata.IMU_RAW, 7, partial=again)
            if not np.array_equal(raw_ts, imu_ts):
                raise InputError(f"{path / rundata.IMU_RAW}: its timestamps are not data.csv's")
            counts = raw.astype(np.int16)
    gt_ts = gt = None
    if (path / rundata.GROUNDTRUTH_DATA).is_file():
        gt_ts, gt = rundata._read_positional(path / rundata.GROUNDTRUTH_DATA, 17, partial=again)
    sensor, sensor_text = _sensor(path)
    return RunContent(path, checked.meta, (path / "meta.json").read_text(), trace, profile, imu_ts, imu_si, counts, gt_ts, gt,
                      sensor, sensor_text, checked.partial)


def from_run_result(result) -> RunContent:
    """A twin.sim.runner.RunResult's content (the arrays its CSV files are, or would be, written from), for twin.dataset.

    A streamed run keeps no rows in memory: its folder's CSV files are read instead.
    """
    s, pose = result.imu_samples, result.pose
    if s is None or result.trace_columns is None:
        return read_folder(result.out)
    path = Path(result.out)
    sensor, sensor_text = _sensor(path)
    ts = s.timestamps_ns()
    gt = np.column_stack([pose["p_RS_R"], pose["q_RS"], pose["v_RS_R"], s.gyro_bias_rad_s, s.accel_bias_m_s2])
    trace = {name: np.asarray(result.trace_columns[name], dtype=float) for name in rundata.TRACE_COLUMNS}
    meta_text = (path / "meta.json").read_text()
    return RunContent(path, json.loads(meta_text), meta_text, trace,
                      {k: np.asarray(v, dtype=float) for k, v in result.profile_columns.items()},
                      ts, np.column_stack([s.gyro_rad_s, s.accel_m_s2]), np.asarray(s.raw).astype(np.int16), ts, gt,
                      sensor, sensor_text)


def default_out(run_dir: str | Path, fmt: str) -> Path:
    """RUN/../RUN_NAME.FORMAT: beside the run folder, never inside it (the folder is replaced whole by a new run)."""
    run = Path(run_dir).absolute()
    return run.parent / f"{run.name}.{fmt}"


def check_format(fmt: str) -> str:
    if fmt not in FORMATS:
        raise InputError(f"unknown format '{fmt}': use {' or '.join(FORMATS)}")
    return fmt


def write(content: RunContent, fmt: str, out: str | Path, progress=None) -> dict[str, int]:
    """Write content as fmt to out (a temporary sibling renamed into place); returns what was written (messages or rows per part).

    progress: called with the fraction done, as the MCAP writer goes.
    """
    from twin.data import export_mat, export_mcap

    with atomic_file(out, "wb") as f:
        if check_format(fmt) == "mcap":
            return export_mcap.write_mcap(content, f, progress)
        run = export_mat.write_mat(content, f)
    return {part: len(run[part]["timestamp_ns" if part in ("imu", "groundtruth") else "time_s"])
            for part in ("trace", "imu", "groundtruth", "profile") if part in run}


def export(run_dir: str | Path, fmt: str, out: str | Path | None = None, progress=None,
           allow_partial: bool = False) -> tuple[Path, RunContent, dict[str, int]]:
    """The library form of the command: export a run folder (twin/output.py's rule for `out`). Returns (out, content, counts).

    A folder whose files are not whole is refused, or with allow_partial exported as far as they go, the output
    marked partial (MCAP metadata "twin.partial", the .mat struct's `partial`)."""
    check_format(fmt)
    run_dir = path_arg(run_dir, "export's run folder")
    out = path_arg(out, "export's out") if out is not None else default_out(run_dir, fmt)
    out = claim_file(out, inputs=(run_dir,))  # before it is read
    content = read_folder(run_dir, allow_partial)
    return out, content, write(content, fmt, out, progress)
