"""Long twin runs written to the run folder as they are simulated, with bounded memory.

A one-piece run (twin.run) keeps every 10 kHz sensor row until the end: about
0.7 GB per 5 simulated minutes. Streamed, the loop runs one second at a time
(loop.iter_loop) and each second's trace rows, IMU samples and ground
truth are formatted and appended to the files at once. The profile's table is
computed a window at a time too (profile.TableSource): the controller holds
the next WINDOW_STEPS entries, the reference the rows around the chunk, and
profile.csv is written in pieces at the end; so memory is that of one chunk,
whatever the duration. The rows are the one-piece run's, byte for byte:

- the chunks are the 10000-cycle pieces twin.run feeds the IMU model anyway
  (run.IMU_CHUNK_CYCLES), so the model makes the same calls and draws;
- every other output is a per-row function of its row (a table row of its
  index, profile.TableSource; np.interp of the reference; the ground-truth
  pose interpolated at an IMU sample time between the two loop rows around
  it, the previous chunk's last row kept for the samples that fall between
  chunks; the CSV text of a value).

Only the tracking metrics in meta.json are sums over the whole run; they are
accumulated per chunk (math.fsum of chunk sums), equal to the one-piece
figures to rounding, not bit for bit.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from twin.rig import loop
from twin.sensor import groundtruth, imu, imu_config
from twin.runfolder import csvio, euroc
from twin.sea.profile import TABLE_STEP_S

CHUNK_CYCLES = 10000  # one second at 10 kHz; must stay run.IMU_CHUNK_CYCLES (the IMU model's pieces)
WINDOW_STEPS = 128  # the controller's first window of the table; later ones are sized by iter_loop
PROFILE_PIECE_ROWS = 100_000  # profile.csv written this many rows at a time
STREAM_ABOVE_S = 300.0  # twin.run streams runs longer than this by itself (a one-piece run: ~0.8 GB at 300 s)


@dataclass
class Summary:
    """What twin.run reads from a Trace for meta.json, for a streamed run."""

    finished: bool
    cycles: int
    slip_cycles: int
    saturated_cycles: int
    wall_s: float


class _Appender:
    """A CSV file written as a header line and then chunks of rows, each formatted as csvio formats a whole file."""

    def __init__(self, path: Path, header: str):
        self._f = open(path, "wb")  # inside runs.atomic_dir's temporary folder: complete before it is renamed
        self._f.write((header + "\n").encode())

    def add(self, columns: list[np.ndarray]) -> None:
        if len(columns[0]):
            self._f.write(csvio.format_columns({f"c{i}": c for i, c in enumerate(columns)}).split(b"\n", 1)[1])

    def close(self) -> None:
        self._f.close()


def write_profile(path: Path, source) -> None:
    """profile.csv from a TableSource, a piece at a time: the bytes csvio.write_columns writes for the whole table."""
    f = None
    try:
        for first in range(0, source.n_rows, PROFILE_PIECE_ROWS):
            cols = source.rows(first, PROFILE_PIECE_ROWS).columns()
            if f is None:
                f = _Appender(path, ",".join(cols))
            f.add(list(cols.values()))
    finally:
        if f is not None:
            f.close()


def _reference_rows(source, t_first_s: float, t_last_s: float):
    """The table rows around [t_first_s, t_last_s]: np.interp on them gives what it gives on the whole table."""
    first = min(max(0, int(t_first_s / TABLE_STEP_S) - 1), source.n_rows - 2)
    return source.rows(first, int(t_last_s / TABLE_STEP_S) + 3 - first)


def write_streamed(folder: Path, model, driver, encoder, motor, trace_every: int, initial_angle_rad: float, source,
                   imu_params: imu_config.ImuParams | None, imu_rng, ideal: bool, control_rate_hz: int, progress=None, fast="auto"):
    """Run and write trace.csv (and the mav0 IMU files unless imu_params is None) into folder.

    source is the profile's profile.TableSource; a SequenceController driver
    holds a window of it (built with n_steps), slid along chunk by chunk.
    Returns (Summary, tracking metrics or None for the open loop, meta.json's "imu" entry or None).
    """
    from twin.runfolder.runs import TRACE_COLUMNS

    open_loop = isinstance(driver, loop.CommandPlayback)
    slices = loop.sensor_slices(model)
    dt = model.opt.timestep
    trace_file = _Appender(folder / "trace.csv", ",".join(TRACE_COLUMNS))
    files = [trace_file]
    if imu_params is not None:
        frame = groundtruth.hinge_frame(model)
        imu_model = imu.Max21100(imu_params, imu_rng, input_rate_hz=control_rate_hz)
        (folder / euroc.IMU_DIR).mkdir(parents=True, exist_ok=True)
        (folder / euroc.GROUNDTRUTH_DIR).mkdir(parents=True, exist_ok=True)
        (folder / euroc.IMU_DIR / "sensor.yaml").write_text(euroc.sensor_yaml(imu_params, frame["T_BS"]))
        data_file = _Appender(folder / euroc.IMU_DIR / "data.csv", euroc.EUROC_IMU_HEADER)
        raw_file = _Appender(folder / euroc.IMU_DIR / "raw.csv", euroc.RAW_HEADER)
        gt_file = _Appender(folder / euroc.GROUNDTRUTH_DIR / "data.csv", euroc.GROUNDTRUTH_HEADER)
        files += [data_file, raw_file, gt_file]
        n_samples, saturation, prev_row = 0, None, None
    abs_sums, sq_sums, max_abs, n_err = [], [], 0.0, 0
    t0 = time.perf_counter()
    k = 0
    try:
        window = None if open_loop else (lambda cs, entries: (cs, source.rows(cs, entries).angle_rad))
        for chunk in loop.iter_loop(model, driver, encoder, motor, trace_every, initial_angle_rad=initial_angle_rad,
                                    chunk_cycles=CHUNK_CYCLES, fast=fast, window=window):
            rec, sens = chunk.trace, chunk.sensors
            t_rows = np.arange(chunk.first_cycle, chunk.first_cycle + len(sens)) * dt  # as Trace.full_time_s
            angle = sens[:, slices["rotor_angle"]][:, 0]
            rate = sens[:, slices["rotor_rate"]][:, 0]
            if open_loop:
                reference = np.full(len(rec), np.nan)
            else:
                near = _reference_rows(source, t_rows[0], t_rows[-1])
                reference = np.interp(rec[:, 0], near.time_s, near.angle_rad)
                e = np.abs(angle - np.interp(t_rows, near.time_s, near.angle_rad))
                abs_sums.append(float(np.sum(e)))
                sq_sums.append(float(np.sum(e * e)))
                max_abs, n_err = max(max_abs, float(np.max(e))), n_err + len(e)
            step = np.where(rec[:, 2] < 0, np.nan, rec[:, 2])
            trace_file.add([rec[:, 0], reference, rec[:, 1], step, rec[:, 3], rec[:, 4], rec[:, 5], rec[:, 6]])
            if imu_params is not None:
                s = imu_model.process(t_rows, sens[:, slices["gyro"]], sens[:, slices["accel"]])
                # The previous chunk's last row brackets the samples that fall between the two chunks.
                if prev_row is not None:
                    t_rows, angle, rate = (np.concatenate(([p], x)) for p, x in zip(prev_row, (t_rows, angle, rate)))
                prev_row = (t_rows[-1], angle[-1], rate[-1])
                if len(s):
                    pose = groundtruth.imu_pose(frame, np.interp(s.time_s, t_rows, angle), np.interp(s.time_s, t_rows, rate))
                    ts = s.timestamps_ns()
                    data_file.add([ts, *s.gyro_rad_s.T, *s.accel_m_s2.T])
                    raw_file.add([ts, *s.raw.T.astype(np.int64)])
                    gt_file.add([ts, *pose["p_RS_R"].T, *pose["q_RS"].T, *pose["v_RS_R"].T,
                                 *s.gyro_bias_rad_s.T, *s.accel_bias_m_s2.T])
                counts = euroc.saturation_counts(s)
                saturation = counts if saturation is None else {a: saturation[a] + counts[a] for a in counts}
                n_samples += len(s)
            k = chunk.first_cycle + len(sens)
            if progress is not None and k % 20000 == 0:
                progress(k, driver.n_cycles if open_loop else driver.n * driver.p.step_cycles)
    finally:
        for f in files:
            f.close()
    summary = Summary(bool(driver.done), k, driver.slip_cycles, driver.saturated_cycles, time.perf_counter() - t0)
    tracking = None
    if not open_loop and n_err:
        tracking = {"mae_rad": math.fsum(abs_sums) / n_err, "maxe_rad": max_abs, "rmse_rad": math.sqrt(math.fsum(sq_sums) / n_err)}
    imu_meta = None
    if imu_params is not None:
        imu_meta = {"ideal": ideal, "samples": n_samples, "T_BS": frame["T_BS"], "drawn_errors": imu_model.drawn_errors(),
                    "saturation": saturation or {}}
    return summary, tracking, imu_meta
