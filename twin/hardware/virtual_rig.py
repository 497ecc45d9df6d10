"""The rig behind the virtual device: the twin's closed loop (plant, encoder, controller, IMU) advanced chunk by chunk on the device's clock, with its telemetry rows."""

from __future__ import annotations

import mujoco
import numpy as np
from twin.rig import loop, plant
from twin.sensor import imu, imu_config
from twin.rig.controller import CONTROL_RATE_HZ, SequenceController
from twin.rig.encoder import Encoder

NO_STEP = 0xFFFF  # step_index while no profile runs
REST_RATE_RAD_S = 1e-9  # slower than this the rotor is at rest (the bridge at 0 V brakes it in ~5 ms)


class TwinLoop:
    """The twin's closed loop, advanced chunk by chunk: plant, encoder, controller and IMU.

    One control cycle is one mj_step, as in twin.rig.loop.run_loop (same order
    of operations: encoder read, controller step, volts held over the step,
    sensordata after the step is the reading at the cycle's time).

    Parameters
    ----------
    axis : {'pitch', 'roll'}
        IMU mounting.
    motor, mount : MotorParams, MountParams
        Plant parameters.
    encoder_params : EncoderParams
        AS5048A model.
    imu_params : ImuParams
        MAX21100 settings and error model.
    seed : int
        Seed of the encoder's and the IMU's random draws.

    Attributes
    ----------
    cycle : int
        Control cycles run since power-on.
    controller : SequenceController or None
        The running controller, None while stopped.
    """

    def __init__(self, axis: str, motor, mount, encoder_params, imu_params: imu_config.ImuParams, seed: int = 0):
        self.model = plant.build_model(axis, motor, mount)
        self.data = mujoco.MjData(self.model)
        mujoco.mj_forward(self.model, self.data)
        slices = loop.sensor_slices(self.model)
        self._gyro, self._accel = slices["gyro"], slices["accel"]
        encoder_seed, self._imu_seeds = np.random.SeedSequence(seed).spawn(2)
        self.encoder = Encoder(encoder_params, np.random.default_rng(encoder_seed))
        self._n_counts = encoder_params.counts_per_rev
        self._step_rad = encoder_params.step_rad
        self.gain_v_per_unit = motor.driver_gain_v_per_unit
        self.cycle = 0
        self.controller: SequenceController | None = None
        self.last_step = NO_STEP  # step_index once a run has ended: the step it ended on
        self._imu_params = imu_params
        self._new_imu(imu_params)

    def _new_imu(self, params: imu_config.ImuParams) -> None:
        # A fresh child stream per (re)configuration keeps every draw seeded.
        self.imu = imu.Max21100(params, np.random.default_rng(self._imu_seeds.spawn(1)[0]),
                                input_rate_hz=CONTROL_RATE_HZ)
        self._imu_times = np.array([-np.inf])
        self._imu_raw = np.zeros((1, 6), dtype=np.int16)
        self.imu_samples = 0  # samples produced since the (re)configuration
        self._imu_first_index = 0  # global sample index of _imu_times[0]

    def set_imu(self, params: imu_config.ImuParams) -> None:
        """Reconfigure the MAX21100 (range, ODR, bandwidth) from the next cycle on."""
        self._imu_params = params
        self._new_imu(params)

    def start(self, controller_params, table_rad, loop: bool) -> None:
        """A new run of the sequence controller over the table, from the next cycle."""
        self.controller = SequenceController(controller_params, np.asarray(table_rad, dtype=float), loop=loop)

    def stop(self) -> None:
        """Controller off: the bridge's output goes to 0 V (the motor brakes on its back-EMF)."""
        if self.controller is not None:
            self.last_step = self.controller.cs
        self.controller = None
        self.data.ctrl[0] = 0.0

    def at_rest(self) -> bool:
        """No controller, no drive, and the rotor stopped: the physics has nothing to do."""
        return self.controller is None and self.data.ctrl[0] == 0.0 and abs(self.data.qvel[0]) < REST_RATE_RAD_S

    def coast(self, n: int) -> None:
        """n cycles at rest without stepping MuJoCo: the sensors read what they read now.

        The IMU model still runs (its noise and bias processes go on), so a
        run after a pause sees the same sensor as one without it.
        """
        sens = np.broadcast_to(self.data.sensordata, (n, self.model.nsensordata))
        self._attach_imu([], self.cycle, n, sens)
        self.cycle += n

    def run_chunk(self, n: int, sample_every: int, origin_cycle: int) -> tuple[list, bool]:
        """Run n cycles, sampling at cycles where (cycle - origin_cycle) % sample_every == 0.

        Returns
        -------
        rows : list of tuple
            Per sample: (cycle, encoder_count, command, step_index, running,
            saturated_since_previous_sample, slip, imu_index, six counts).
        finished : bool
            The controller reached the end of its profile in this chunk.
        """
        model, data = self.model, self.data
        qpos, ctrl, sd = data.qpos, data.ctrl, data.sensordata
        counts, mj_step = self.encoder.counts, mujoco.mj_step
        n_counts, half, step_rad, gain = self._n_counts, self._n_counts // 2, self._step_rad, self.gain_v_per_unit
        ctl = self.controller
        cstep = ctl.step if ctl is not None else None
        sens = np.empty((n, model.nsensordata))
        rows = []
        finished = False
        first = self.cycle
        phase = (first - origin_cycle) % sample_every
        next_sample = 0 if phase == 0 else sample_every - phase
        sat_seen = ctl.saturated_cycles if ctl is not None else 0
        for i in range(n):
            c = counts(qpos[0])
            if cstep is not None:
                mc = cstep((c - n_counts if c >= half else c) * step_rad)
                ctrl[0] = mc * gain
            else:
                mc = 0.0
            if i == next_sample:
                if ctl is not None:
                    sat = ctl.saturated_cycles
                    rows.append([first + i, c, mc, ctl.cs, cstep is not None, sat > sat_seen, ctl.slip_cycles > 0])
                    sat_seen = sat
                else:
                    rows.append([first + i, c, mc, self.last_step, False, False, False])
                next_sample += sample_every
            if cstep is not None and ctl.done:
                # The last step's time has passed: motor off from the next cycle (deviation 7).
                cstep, finished = None, True
                ctrl[0] = 0.0
            mj_step(model, data)
            sens[i] = sd
        self.cycle = first + n
        if finished:
            self.last_step = ctl.cs
            self.controller = None
        self._attach_imu(rows, first, n, sens)
        return rows, finished

    def _attach_imu(self, rows: list, first: int, n: int, sens: np.ndarray) -> None:
        """Append to each row the latest MAX21100 sample at or before its cycle."""
        t = (first + np.arange(n)) / CONTROL_RATE_HZ
        samples = self.imu.process(t, sens[:, self._gyro], sens[:, self._accel])
        if len(samples):
            # Keep the previous last sample in front: a row before this chunk's first sample uses it.
            self._imu_first_index += len(self._imu_times) - 1
            self._imu_times = np.concatenate((self._imu_times[-1:], samples.time_s))
            self._imu_raw = np.concatenate((self._imu_raw[-1:], samples.raw))
            self.imu_samples += len(samples)
        if not rows:
            return
        row_t = np.array([r[0] for r in rows]) / CONTROL_RATE_HZ
        # A sample at exactly the row's time is in it (equal doubles, see Max21100.process).
        j = np.searchsorted(self._imu_times, row_t + 1e-12, side="right") - 1
        for r, k in zip(rows, j.tolist()):
            r.append(self._imu_first_index + k if k > 0 or np.isfinite(self._imu_times[0]) else -1)
            r.extend(self._imu_raw[max(k, 0)].tolist())
