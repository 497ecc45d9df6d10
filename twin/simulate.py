"""The closed loop at 10 kHz: encoder -> sequence controller -> L6234 -> MuJoCo <dcmotor>.

One control cycle is one mj_step (the model's timestep is the control period).
In cycle k, at time t_k = k dt, the encoder reads the rotor, the controller
computes mc, and the driver's voltage is held over [t_k, t_k + dt) (zero-order
hold, as the PWM does). Samples are stamped with t_k, the time before the step.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable

import mujoco
import numpy as np

from twin import plant
from twin.controller import SequenceController
from twin.encoder import Encoder


@dataclass
class Trace:
    """Per-cycle records, decimated to the trace rate; full-rate angle for the metrics."""

    time_s: np.ndarray
    target_rad: np.ndarray
    step_index: np.ndarray
    encoder_rad: np.ndarray
    angle_rad: np.ndarray
    rate_rad_s: np.ndarray
    command: np.ndarray
    full_time_s: np.ndarray
    full_angle_rad: np.ndarray
    finished: bool
    cycles: int
    slip_cycles: int
    saturated_cycles: int
    wall_s: float
    extra: dict = field(default_factory=dict)


def progress_printer(label: str, t0: float) -> Callable[[int, int], None]:
    """Progress on stderr: one updating line on a terminal, else a line per 10 % of long runs."""
    import sys

    tty = sys.stderr.isatty()
    last = [-1]

    def show(done_cycles: int, total: int) -> None:
        pct = 100.0 * done_cycles / max(total, 1)
        if tty:
            print(f"\r{label}: {pct:5.1f} %  ({time.perf_counter() - t0:.1f} s)", end="", file=sys.stderr, flush=True)
        elif total >= 1_000_000 and int(pct // 10) > last[0]:
            last[0] = int(pct // 10)
            print(f"{label}: {pct:5.1f} %  ({time.perf_counter() - t0:.1f} s)", file=sys.stderr, flush=True)

    return show


def closed_loop(
    model: mujoco.MjModel,
    controller: SequenceController,
    encoder: Encoder,
    motor: plant.MotorParams,
    trace_every: int = 10,
    max_cycles: int | None = None,
    initial_angle_rad: float = 0.0,
    progress: Callable[[int, int], None] | None = None,
) -> Trace:
    """Run the controller until it finishes the profile (or max_cycles)."""
    nominal = controller.n * controller.p.step_cycles
    max_cycles = max_cycles if max_cycles is not None else 2 * nominal
    data = mujoco.MjData(model)
    data.qpos[0] = initial_angle_rad
    mujoco.mj_forward(model, data)
    gain = motor.driver_gain_v_per_unit
    n_trace = max_cycles // trace_every + 1
    rec = np.empty((n_trace, 7))
    full_angle = np.empty(max_cycles)
    qpos, qvel, ctrl = data.qpos, data.qvel, data.ctrl
    step, read, mj_step = controller.step, encoder.read, mujoco.mj_step
    t0 = time.perf_counter()
    k = 0
    j = 0
    while k < max_cycles and not controller.done:
        angle = qpos[0]
        cp = read(angle)
        mc = step(cp)
        ctrl[0] = mc * gain
        full_angle[k] = angle
        if k % trace_every == 0:
            rec[j] = (data.time, controller.tps[controller.cs], controller.cs, cp, angle, qvel[0], mc)
            j += 1
        mj_step(model, data)
        k += 1
        if progress is not None and k % 20000 == 0:
            progress(k, nominal)
    wall = time.perf_counter() - t0
    rec = rec[:j]
    return Trace(
        time_s=rec[:, 0],
        target_rad=rec[:, 1],
        step_index=rec[:, 2].astype(np.int64),
        encoder_rad=rec[:, 3],
        angle_rad=rec[:, 4],
        rate_rad_s=rec[:, 5],
        command=rec[:, 6],
        full_time_s=np.arange(k) * model.opt.timestep,
        full_angle_rad=full_angle[:k].copy(),
        finished=controller.done,
        cycles=k,
        slip_cycles=controller.slip_cycles,
        saturated_cycles=controller.saturated_cycles,
        wall_s=wall,
    )


def open_loop(
    model: mujoco.MjModel,
    command: np.ndarray,
    encoder: Encoder,
    motor: plant.MotorParams,
    trace_every: int = 10,
    progress: Callable[[int, int], None] | None = None,
) -> Trace:
    """Apply a command per cycle (e.g. the chirp) with the controller off."""
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    n = len(command)
    limit = plant.command_limit(motor)
    mc_all = np.clip(np.asarray(command, dtype=float), -limit, limit)
    volts = (mc_all * motor.driver_gain_v_per_unit).tolist()
    rec = np.empty((n // trace_every + 1, 4))
    full_angle = np.empty(n)
    qpos, qvel, ctrl = data.qpos, data.qvel, data.ctrl
    t0 = time.perf_counter()
    j = 0
    for k in range(n):
        angle = qpos[0]
        cp = encoder.read(angle)
        ctrl[0] = volts[k]
        full_angle[k] = angle
        if k % trace_every == 0:
            rec[j] = (data.time, cp, angle, qvel[0])
            j += 1
        mujoco.mj_step(model, data)
        if progress is not None and (k + 1) % 20000 == 0:
            progress(k + 1, n)
    wall = time.perf_counter() - t0
    rec = rec[:j]
    nan = np.full(j, np.nan)
    return Trace(
        time_s=rec[:, 0],
        target_rad=nan,
        step_index=np.full(j, -1, dtype=np.int64),
        encoder_rad=rec[:, 1],
        angle_rad=rec[:, 2],
        rate_rad_s=rec[:, 3],
        command=mc_all[::trace_every][:j],
        full_time_s=np.arange(n) * model.opt.timestep,
        full_angle_rad=full_angle,
        finished=True,
        cycles=n,
        slip_cycles=0,
        saturated_cycles=int(np.count_nonzero(np.abs(np.asarray(command)) > limit)),
        wall_s=wall,
    )
