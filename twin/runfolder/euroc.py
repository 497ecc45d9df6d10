"""The IMU files of the run folder, in the EuRoC/ASL layout (docs/design.md, docs/hardware.md).

    mav0/imu0/data.csv                            timestamps [ns], gyro [rad/s], accel [m/s^2], frame S
    mav0/imu0/raw.csv                             the same samples as int16 register counts
    mav0/imu0/sensor.yaml                         kalibr-style noise figures, T_BS, range, bandwidth
    mav0/state_groundtruth_estimate0/data.csv     p_RS_R, q_RS (w first), v_RS_R, b_w_RS_S, b_a_RS_S
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from twin.sensor import imu
from twin.runfolder import csvio
from twin.cli import atomic_file

GROUNDTRUTH_HEADER = (
    "#timestamp,p_RS_R_x [m],p_RS_R_y [m],p_RS_R_z [m],q_RS_w [],q_RS_x [],q_RS_y [],q_RS_z [],"
    "v_RS_R_x [m s^-1],v_RS_R_y [m s^-1],v_RS_R_z [m s^-1],"
    "b_w_RS_S_x [rad s^-1],b_w_RS_S_y [rad s^-1],b_w_RS_S_z [rad s^-1],"
    "b_a_RS_S_x [m s^-2],b_a_RS_S_y [m s^-2],b_a_RS_S_z [m s^-2]"
)
IMU_DIR = Path("mav0/imu0")
GROUNDTRUTH_DIR = Path("mav0/state_groundtruth_estimate0")


def _write(path: Path, header: str, columns: list[np.ndarray]) -> None:
    cols = {f"c{i}": c for i, c in enumerate(columns)}
    body = csvio.format_columns(cols).split(b"\n", 1)[1]
    with atomic_file(path, "wb") as f:
        f.write((header + "\n").encode())
        f.write(body)


def write_imu(run_dir: Path, samples: imu.ImuSamples, params: imu.ImuParams, t_bs: np.ndarray, pose: dict[str, np.ndarray],
              csv: bool = True) -> None:
    """Write the four IMU files under run_dir (a folder being filled, see twin.runfolder.runs); csv=False: sensor.yaml alone."""
    (run_dir / IMU_DIR).mkdir(parents=True, exist_ok=True)
    if not csv:
        with atomic_file(run_dir / IMU_DIR / "sensor.yaml") as f:
            f.write(imu.sensor_yaml(params, t_bs))
        return
    (run_dir / GROUNDTRUTH_DIR).mkdir(parents=True, exist_ok=True)
    ts = samples.timestamps_ns()

    def sensor() -> None:
        _write(run_dir / IMU_DIR / "data.csv", imu.EUROC_IMU_HEADER, [ts, *samples.gyro_rad_s.T, *samples.accel_m_s2.T])
        _write(run_dir / IMU_DIR / "raw.csv", imu.RAW_HEADER, [ts, *samples.raw.T.astype(np.int64)])
        with atomic_file(run_dir / IMU_DIR / "sensor.yaml") as f:
            f.write(imu.sensor_yaml(params, t_bs))

    def ground_truth() -> None:  # the largest file: on a thread of its own
        gt = [ts, *pose["p_RS_R"].T, *pose["q_RS"].T, *pose["v_RS_R"].T, *samples.gyro_bias_rad_s.T, *samples.accel_bias_m_s2.T]
        _write(run_dir / GROUNDTRUTH_DIR / "data.csv", GROUNDTRUTH_HEADER, gt)

    csvio.write_side_by_side([sensor, ground_truth])


def saturation_counts(samples: imu.ImuSamples) -> dict[str, int]:
    """Saturated samples per axis, for meta.json."""
    names = ("gyro_x", "gyro_y", "gyro_z", "accel_x", "accel_y", "accel_z")
    return {n: int(c) for n, c in zip(names, samples.saturated.sum(axis=0))}
