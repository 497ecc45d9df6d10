"""SYNTHETIC "hardware" run folders made from twin runs, for testing compare and calibrate.

Nothing here is a real log. A twin run (possibly made with perturbed parameter
files: a motor constant 10 % off, extra friction, a noisier gyro) is turned
into a folder shaped like an imported hardware run:

- meta.json says ``"source": "hardware"`` and ``"synthetic": {...}`` with every
  perturbation, so that no report can mistake it for a real log;
- trace.csv loses what hardware lacks (angle_rad, rate_rad_s are left empty)
  and the ground truth folder is removed; raw.csv too (it would no longer
  match the resampled data.csv);
- the whole log is put on one foreign clock, a logger's that lags by
  ``offset_s`` and runs fast by ``drift_ppm``: the row at logger time t holds
  what the twin had at ``t / (1 + drift) - offset`` (the model of
  :mod:`twin.validation.alignment`), every column alike (one clock per log): the
  measured ones (encoder_rad, command, the IMU's gyro and accel) and the
  reference by linear interpolation, step_index and target_rad (a staircase)
  by the previous value; meta.json says ``"time_base": "foreign"``
  (twin/runfolder/runs.py), so twin.compare fits the clock.

The move is linear interpolation, which averages neighbouring samples: with
a non-zero offset or drift the IMU's white noise at the shortest taus comes
out up to ~30 % lower than the twin run's (seen on the Allan curves at 1-2 ms).
Noise fixtures are therefore made with offset 0 and drift 0, where the
samples are taken exactly as they are.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np

from twin.runfolder import csvio, runs
from twin.output import atomic_dir
from twin.runfolder.layout import GROUNDTRUTH_DATA, IMU_DATA, IMU_RAW, TRACE_COLUMNS
from twin.runfolder.rundata import _read_named, _read_positional

MEASURED = ("encoder_rad", "command")  # what the device measures or computes from measurements
LINEAR = MEASURED + ("reference_rad",)  # continuous signals: linear interpolation
HELD = ("step_index", "target_rad")  # staircases, held from one step to the next: the previous value


def hardware_like(twin_run: str | Path, out_dir: str | Path, offset_s: float = 0.0, drift_ppm: float = 0.0,
                  perturbations: dict | None = None) -> Path:
    """Write a SYNTHETIC hardware-shaped copy of a twin run folder.

    Parameters
    ----------
    twin_run : str or Path
        A folder written by ``python -m twin.run``.
    out_dir : str or Path
        The folder to write (replaced if it exists).
    offset_s : float
        How late the device's measurements are timestamped.
    drift_ppm : float
        How fast the device's clock runs against the twin's.
    perturbations : dict, optional
        The parameter changes the twin run was made with, recorded in meta.json.

    Returns
    -------
    Path
        out_dir.
    """
    src, out = Path(twin_run), Path(out_dir)
    meta = json.loads((src / "meta.json").read_text())
    trace = _read_named(src / "trace.csv", TRACE_COLUMNS, required=("time_s",))
    scale = 1.0 + drift_ppm * 1e-6

    def on_device_clock(t_s: np.ndarray, values: np.ndarray, t_device_s: np.ndarray) -> np.ndarray:
        # Before the record starts the rig was at rest: hold the first value.
        return np.interp(t_device_s / scale - offset_s, t_s, values)

    def held_on_device_clock(t_s: np.ndarray, values: np.ndarray, t_device_s: np.ndarray) -> np.ndarray:
        # The value of the last sample at or before the twin time (the first one before the record).
        i = np.searchsorted(t_s, t_device_s / scale - offset_s, side="right") - 1
        return values[np.clip(i, 0, len(values) - 1)]

    t = trace["time_s"]
    new = dict(trace)
    for name in LINEAR:
        new[name] = on_device_clock(t, trace[name], t)
    for name in HELD:
        new[name] = held_on_device_clock(t, trace[name], t)
    # Hardware has no true rotor state.
    new["angle_rad"] = np.full_like(t, np.nan)
    new["rate_rad_s"] = np.full_like(t, np.nan)
    meta = {**meta, "source": "hardware", "tracking": None, "time_base": runs.TIME_BASE_FOREIGN,
            "synthetic": {"note": "SYNTHETIC fixture made from a twin run by twin.validation.synthetic; not a real log",
                          "from_run": str(src), "offset_s": offset_s, "drift_ppm": drift_ppm,
                          "perturbations": perturbations or {}}}
    with atomic_dir(out) as tmp:
        shutil.copy2(src / "profile.csv", tmp / "profile.csv")
        csvio.write_columns(tmp / "trace.csv", new)
        if (src / IMU_DATA).is_file():
            (tmp / IMU_DATA).parent.mkdir(parents=True)
            header = (src / IMU_DATA).read_text().splitlines()[0]
            stamps_ns, cols = _read_positional(src / IMU_DATA, 7)
            ti = stamps_ns * 1e-9
            moved = np.column_stack([on_device_clock(ti, cols[:, c], ti) for c in range(6)])
            rows = [f"{int(s)}," + ",".join(repr(float(v)) for v in r) for s, r in zip(stamps_ns, moved)]
            (tmp / IMU_DATA).write_text(header + "\n" + "\n".join(rows) + "\n")
            sensor = src / IMU_DATA.parent / "sensor.yaml"
            if sensor.is_file():
                shutil.copy2(sensor, tmp / IMU_DATA.parent / "sensor.yaml")
        csvio.write_json(tmp / "meta.json", meta)
    assert not (out / GROUNDTRUTH_DATA).exists() and not (out / IMU_RAW).exists()
    return out
