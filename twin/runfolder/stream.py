"""The one closed-loop driver of a twin run: the loop one second at a time, each second's rows handed to a sink.

drive() runs the loop one second at a time (loop.iter_loop) and hands each
second's trace rows, tracking error, IMU samples and ground truth to a sink: a
streamed run's FileSink formats and appends them to the run folder's files at
once, with bounded memory; a one-piece run's MemorySink (twin/sim/runner.py)
keeps them, the 1 kHz trace rows and the IMU's samples, not the 10 kHz
sensor rows. Streamed, the profile's table is computed a window at a time too
(profile.TableSource): the controller holds the next WINDOW_STEPS entries,
the reference the rows around the chunk, and profile.csv is written in pieces
at the end; so memory is that of one chunk, whatever the duration. The rows
are the same whichever the sink, byte for byte:

- the chunks are the same 10000-cycle pieces for both sinks, so the IMU model
  makes the same calls and draws;
- every other output is a per-row function of its row (a table row of its
  index, profile.TableSource; np.interp of the reference; the ground-truth
  pose interpolated at an IMU sample time between the two loop rows around
  it, the previous chunk's last row kept for the samples that fall between
  chunks; the CSV text of a value).

Only the tracking metrics in meta.json are sums over the whole run: the
FileSink accumulates them per chunk (math.fsum of chunk sums), equal to the
one-piece figures to rounding, not bit for bit; the MemorySink computes them
over the whole run at once, as one piece always has.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from twin.rig import loop, metrics
from twin.sensor import groundtruth, imu, imu_config
from twin.runfolder import csvio, euroc
from twin.runfolder.layout import TRACE_COLUMNS
from twin.sea.profile import TABLE_STEP_S

CHUNK_CYCLES = 10000  # one second at 10 kHz: the IMU model's pieces, for both sinks
WINDOW_STEPS = 128  # the controller's first window of the table; later ones are sized by iter_loop
PROFILE_PIECE_ROWS = 100_000  # profile.csv written this many rows at a time
STREAM_ABOVE_S = 300.0  # twin.run streams runs longer than this by itself (a one-piece run peaked at 572 MB for 290 s)


@dataclass
class Summary:
    """What twin.run reads from a Trace for meta.json, for a streamed run."""

    finished: bool
    cycles: int
    slip_cycles: int
    saturated_cycles: int
    wall_s: float


def write_profile(path: Path, source) -> None:
    """profile.csv from a TableSource, a piece at a time: the bytes csvio.write_columns writes for the whole table."""
    f = None
    try:
        for first in range(0, source.n_rows, PROFILE_PIECE_ROWS):
            cols = source.rows(first, PROFILE_PIECE_ROWS).columns()
            if f is None:
                f = csvio.CsvAppender.create(path, ",".join(cols))
            f.add(list(cols.values()))
    finally:
        if f is not None:
            f.close()


def _reference_rows(source, t_first_s: float, t_last_s: float):
    """The table rows around [t_first_s, t_last_s]: np.interp on them gives what it gives on the whole table."""
    first = min(max(0, int(t_first_s / TABLE_STEP_S) - 1), source.n_rows - 2)
    return source.rows(first, int(t_last_s / TABLE_STEP_S) + 3 - first)


class FileSink:
    """Each chunk's rows appended to the run folder's files as they come: a streamed run."""

    def __init__(self, folder: Path, imu_params, frame):
        # Inside runs.atomic_dir's temporary folder: complete before it is renamed into place.
        self._files = [csvio.CsvAppender.create(folder / "trace.csv", ",".join(TRACE_COLUMNS))]
        if imu_params is not None:
            (folder / euroc.IMU_DIR).mkdir(parents=True, exist_ok=True)
            (folder / euroc.GROUNDTRUTH_DIR).mkdir(parents=True, exist_ok=True)
            (folder / euroc.IMU_DIR / "sensor.yaml").write_text(euroc.sensor_yaml(imu_params, frame["T_BS"]))
            self._files += [csvio.CsvAppender.create(folder / euroc.IMU_DIR / "data.csv", euroc.EUROC_IMU_HEADER),
                            csvio.CsvAppender.create(folder / euroc.IMU_DIR / "raw.csv", euroc.RAW_HEADER),
                            csvio.CsvAppender.create(folder / euroc.GROUNDTRUTH_DIR / "data.csv", euroc.GROUNDTRUTH_HEADER)]
        self._abs_sums, self._sq_sums, self._max_abs, self._n = [], [], 0.0, 0

    def trace(self, columns: list[np.ndarray]) -> None:
        self._files[0].add(columns)

    def error(self, abs_error_rad: np.ndarray) -> None:
        self._abs_sums.append(float(np.sum(abs_error_rad)))
        self._sq_sums.append(float(np.sum(abs_error_rad * abs_error_rad)))
        self._max_abs, self._n = max(self._max_abs, float(np.max(abs_error_rad))), self._n + len(abs_error_rad)

    def imu(self, samples, pose) -> None:
        if not len(samples):
            return
        ts = samples.timestamps_ns()
        self._files[1].add([ts, *samples.gyro_rad_s.T, *samples.accel_m_s2.T])
        self._files[2].add([ts, *samples.raw.T.astype(np.int64)])
        self._files[3].add([ts, *pose["p_RS_R"].T, *pose["q_RS"].T, *pose["v_RS_R"].T,
                            *samples.gyro_bias_rad_s.T, *samples.accel_bias_m_s2.T])

    def tracking(self) -> dict | None:
        """Accumulated per chunk (math.fsum of chunk sums): the one-piece figures to rounding, in bounded memory."""
        if not self._n:
            return None
        return {"mae_rad": math.fsum(self._abs_sums) / self._n, "maxe_rad": self._max_abs,
                "rmse_rad": math.sqrt(math.fsum(self._sq_sums) / self._n)}

    def close(self) -> None:
        for f in self._files:
            f.close()


class MemorySink:
    """Each chunk's rows kept, joined at the end: a one-piece run (the trace's rows, the IMU samples, the pose)."""

    def __init__(self):
        self._trace, self._errors, self._samples, self._poses = [], [], [], []

    def trace(self, columns: list[np.ndarray]) -> None:
        self._trace.append(columns)

    def error(self, abs_error_rad: np.ndarray) -> None:
        self._errors.append(abs_error_rad)

    def imu(self, samples, pose) -> None:
        self._samples.append(samples)
        if pose is not None:
            self._poses.append(pose)

    def tracking(self) -> dict | None:
        """Over the whole run at once (metrics.tracking), as one piece has always computed it."""
        return metrics.tracking(np.concatenate(self._errors)) if self._errors else None

    def trace_columns(self) -> list[np.ndarray]:
        return [np.concatenate(c) for c in zip(*self._trace)]

    def samples(self):
        return imu.ImuSamples.concatenate(self._samples)

    def pose(self) -> dict[str, np.ndarray]:
        return {k: np.concatenate([p[k] for p in self._poses]) for k in self._poses[0]} if self._poses else {}

    def close(self) -> None:
        pass


def drive(model, driver, encoder, motor, trace_every: int, initial_angle_rad: float, source, imu_params, imu_rng,
          ideal: bool, control_rate_hz: int, sink, progress=None, fast="auto", windowed: bool = True):
    """The closed loop over the profile, one second at a time, each second's rows handed to sink: the one driver.

    A streamed run's sink appends them to the run folder's files (FileSink), a
    one-piece run's keeps them (MemorySink). source is the profile's
    profile.TableSource; with windowed, a SequenceController driver holds a
    window of it (built with n_steps), slid along chunk by chunk. Returns
    (Summary, meta.json's "imu" entry or None); the tracking metrics are the sink's.
    """
    open_loop = isinstance(driver, loop.CommandPlayback)
    slices = loop.sensor_slices(model)
    dt = model.opt.timestep
    if imu_params is not None:
        frame = groundtruth.hinge_frame(model)
        imu_model = imu.Max21100(imu_params, imu_rng, input_rate_hz=control_rate_hz)
        n_samples, saturation, prev_row = 0, None, None
    t0 = time.perf_counter()
    k = 0
    window = (lambda cs, entries: (cs, source.rows(cs, entries).angle_rad)) if windowed and not open_loop else None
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
            sink.error(np.abs(angle - np.interp(t_rows, near.time_s, near.angle_rad)))
        step = np.where(rec[:, 2] < 0, np.nan, rec[:, 2])
        sink.trace([rec[:, 0], reference, rec[:, 1], step, rec[:, 3], rec[:, 4], rec[:, 5], rec[:, 6]])
        if imu_params is not None:
            s = imu_model.process(t_rows, sens[:, slices["gyro"]], sens[:, slices["accel"]])
            # The previous chunk's last row brackets the samples that fall between the two chunks.
            if prev_row is not None:
                t_rows, angle, rate = (np.concatenate(([p], x)) for p, x in zip(prev_row, (t_rows, angle, rate)))
            prev_row = (t_rows[-1], angle[-1], rate[-1])
            pose = None
            if len(s):
                pose = groundtruth.imu_pose(frame, np.interp(s.time_s, t_rows, angle), np.interp(s.time_s, t_rows, rate))
            sink.imu(s, pose)
            counts = euroc.saturation_counts(s)
            saturation = counts if saturation is None else {a: saturation[a] + counts[a] for a in counts}
            n_samples += len(s)
        k = chunk.first_cycle + len(sens)
        if progress is not None and k % 20000 == 0:
            progress(k, driver.n_cycles if open_loop else driver.n * driver.p.step_cycles)
    summary = Summary(bool(driver.done), k, driver.max_slip_cycles, driver.saturated_cycles, time.perf_counter() - t0)
    imu_meta = None
    if imu_params is not None:
        imu_meta = {"ideal": ideal, "samples": n_samples, "T_BS": frame["T_BS"], "drawn_errors": imu_model.drawn_errors(),
                    "saturation": saturation or {}}
    return summary, imu_meta


def write_streamed(folder: Path, model, driver, encoder, motor, trace_every: int, initial_angle_rad: float, source,
                   imu_params: imu_config.ImuParams | None, imu_rng, ideal: bool, control_rate_hz: int, progress=None, fast="auto"):
    """Run and write trace.csv (and the mav0 IMU files unless imu_params is None) into folder, as they are simulated.

    Returns (Summary, tracking metrics or None for the open loop, meta.json's "imu" entry or None).
    """
    sink = FileSink(folder, imu_params, groundtruth.hinge_frame(model) if imu_params is not None else None)
    try:
        summary, imu_meta = drive(model, driver, encoder, motor, trace_every, initial_angle_rad, source, imu_params, imu_rng,
                                  ideal, control_rate_hz, sink, progress, fast)
    finally:
        sink.close()
    return summary, sink.tracking(), imu_meta
