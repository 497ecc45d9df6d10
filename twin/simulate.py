"""The loop at 10 kHz: encoder -> controller -> L6234 -> MuJoCo <dcmotor>, with the sensors recorded.

One control cycle is one mj_step (the model's timestep is the control period).
In cycle k, at time t_k = k dt, the encoder reads the rotor, the controller
computes mc, and the driver's voltage is held over [t_k, t_k + dt) (zero-order
hold, as the PWM does). After the step, MuJoCo's sensordata describes the
state at t_k, the state that step started from (FACTS.md), with the
acceleration the held voltage produced: that row is the sensors' reading at t_k.

The closed loop runs the sequence controller; the open loop (the chirp) plays
a command per cycle with the controller off. Both share one loop.
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass
from typing import Callable

import mujoco
import numpy as np

from twin import plant
from twin.controller import SequenceController
from twin.encoder import Encoder


class CommandPlayback:
    """A command per cycle, in place of the controller (open loop: the chirp).

    Offers the controller's interface the loop uses: step(cp) -> mc, done,
    cs (-1: no table step) and target() (NaN: no target).
    """

    def __init__(self, command: np.ndarray, limit: float):
        mc = np.clip(np.asarray(command, dtype=float), -limit, limit)
        self.saturated_cycles = int(np.count_nonzero(np.abs(np.asarray(command)) > limit))
        self._mc = mc.tolist()
        self.n_cycles = len(self._mc)
        self.k = 0
        self.cs = -1
        self.done = self.n_cycles == 0
        self.slip_cycles = 0

    def target(self) -> float:
        return float("nan")

    def step(self, cp: float) -> float:
        mc = self._mc[self.k]
        self.k += 1
        self.done = self.k >= self.n_cycles
        return mc


@dataclass
class Trace:
    """The loop's records: decimated controller rows and full-rate sensor rows.

    trace: columns time_s, target_rad, step_index, encoder_rad, angle_rad,
    rate_rad_s, command at every `trace_every`-th cycle. sensors: one row of
    MuJoCo's sensordata per cycle (the reading at t_k), named by `sensor_slices`.
    """

    trace: np.ndarray
    sensors: np.ndarray
    sensor_slices: dict[str, slice]
    timestep_s: float
    finished: bool
    cycles: int
    slip_cycles: int
    saturated_cycles: int
    wall_s: float

    @property
    def time_s(self) -> np.ndarray:
        return self.trace[:, 0]

    def column(self, name: str) -> np.ndarray:
        i = ("time_s", "target_rad", "step_index", "encoder_rad", "angle_rad", "rate_rad_s", "command").index(name)
        return self.trace[:, i]

    def sensor(self, name: str) -> np.ndarray:
        """Full-rate readings of one MuJoCo sensor ('accel', 'gyro', 'rotor_angle', 'rotor_rate')."""
        return self.sensors[:, self.sensor_slices[name]]

    @property
    def full_time_s(self) -> np.ndarray:
        return np.arange(self.cycles) * self.timestep_s


def sensor_slices(model: mujoco.MjModel) -> dict[str, slice]:
    return {model.sensor(i).name: slice(model.sensor_adr[i], model.sensor_adr[i] + model.sensor_dim[i]) for i in range(model.nsensor)}


def progress_printer(label: str, t0: float) -> Callable[[int, int], None]:
    """Progress on stderr: one updating line on a terminal, else a line per 10 % of long runs."""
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


def run_loop(
    model: mujoco.MjModel,
    controller: SequenceController | CommandPlayback,
    encoder: Encoder,
    motor: plant.MotorParams,
    trace_every: int = 10,
    max_cycles: int | None = None,
    initial_angle_rad: float = 0.0,
    progress: Callable[[int, int], None] | None = None,
) -> Trace:
    """Run until the controller is done (or max_cycles, default twice the nominal length)."""
    if isinstance(controller, SequenceController):
        nominal = controller.n * controller.p.step_cycles
        target = lambda: controller.tps[controller.cs]  # noqa: E731
    else:
        nominal = controller.n_cycles
        target = controller.target
    max_cycles = max_cycles if max_cycles is not None else 2 * nominal
    data = mujoco.MjData(model)
    data.qpos[0] = initial_angle_rad
    mujoco.mj_forward(model, data)
    gain = motor.driver_gain_v_per_unit
    rec = np.empty((max_cycles // trace_every + 1, 7))
    sens = np.empty((max_cycles, model.nsensordata))
    qpos, qvel, ctrl, sd = data.qpos, data.qvel, data.ctrl, data.sensordata
    step, read, mj_step = controller.step, encoder.read, mujoco.mj_step
    t0 = time.perf_counter()
    k = j = 0
    while k < max_cycles and not controller.done:
        angle = qpos[0]
        cp = read(angle)
        mc = step(cp)
        ctrl[0] = mc * gain
        if k % trace_every == 0:
            rec[j] = (k * model.opt.timestep, target(), controller.cs, cp, angle, qvel[0], mc)
            j += 1
        mj_step(model, data)
        sens[k] = sd
        k += 1
        if progress is not None and k % 20000 == 0:
            progress(k, nominal)
    return Trace(
        trace=rec[:j],
        sensors=sens[:k],
        sensor_slices=sensor_slices(model),
        timestep_s=model.opt.timestep,
        finished=controller.done,
        cycles=k,
        slip_cycles=controller.slip_cycles,
        saturated_cycles=controller.saturated_cycles,
        wall_s=time.perf_counter() - t0,
    )
