"""Upload a motion profile and the controller parameters to the device, every frame acknowledged (`python -m twin.upload`).

    prepared = prepare(UploadSettings(port="/dev/ttyACM0", profile="regular"))   # files read and checked, no port yet
    done = upload(prepared)                                                        # LinkError when the device refuses

Sends, in this order: SET_THRESHOLDS (controller.toml, the command limit
from the motor), SET_GAINS (gains.toml), SET_IMU (only with --imu-params),
SET_TELEMETRY (only with --telemetry-rate-hz), then the profile's 10 ms table
as PROFILE_BEGIN, chunks of 60 points and PROFILE_END with the table's CRC.
Each command waits for its ACK and is resent (same seq) when none comes in
--timeout seconds, up to --retries times; the device answers a repeat without
executing it twice. A refusal (NACK) ends the upload with the device's reason.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from twin.rig import plant
from twin.sensor import imu_config
from twin.hardware import protocol as P
from twin.hardware.device import check_link_controller
from twin.sea import profile as profile_mod
from twin.rig.controller import load_controller
from twin.errors import InputError
from twin.hardware.link import DEFAULT_RETRIES, DEFAULT_TIMEOUT_S, DeviceClient, LinkError, open_port


@dataclasses.dataclass(frozen=True)
class UploadSettings:
    """What to send, and how (python -m twin.upload's options)."""

    port: str  # device path (/dev/ttyACM0, a pty) or pyserial URL
    profile: str  # regular, irregular, static, sweep or a CSV with time_s,angle_rad
    axis: str = "pitch"
    duration_s: float | None = None
    seed: int = 0
    controller_params: str | Path | None = None
    gains: str | Path | None = None
    motor_params: str | Path | None = None
    imu_params: str | Path | None = None  # also send these MAX21100 settings
    telemetry_rate_hz: int | None = None  # also set the telemetry rate
    send_params: bool = True  # False: the profile only
    stop: bool = False  # stop a running profile first (otherwise refused)
    start: bool = False  # START the profile after the upload
    timeout_s: float = DEFAULT_TIMEOUT_S
    retries: int = DEFAULT_RETRIES


@dataclasses.dataclass(frozen=True)
class Prepared:
    """An upload with every file read and checked, before the port is touched."""

    settings: UploadSettings
    table_rad: np.ndarray
    duration_s: float
    controller: object  # ControllerParams
    imu_params: object | None  # ImuParams


@dataclasses.dataclass(frozen=True)
class Uploaded:
    """What the device acknowledged."""

    points: int
    duration_s: float
    crc: int
    wall_s: float
    sent: tuple[str, ...]  # the settings sent besides the profile
    retries: int  # frames resent
    started: bool


def prepare(a: UploadSettings) -> Prepared:
    """Read and check everything from files before the port is touched; InputError for bad input."""
    if not a.timeout_s > 0 or a.retries < 0:
        raise InputError("--timeout must be positive and --retries not negative")
    if a.telemetry_rate_hz is not None and (not 1 <= a.telemetry_rate_hz <= 10000 or 10000 % a.telemetry_rate_hz):
        raise InputError(f"--telemetry-rate-hz must divide 10000, got {a.telemetry_rate_hz}")
    from twin.sea.profile import build_source
    from twin.sea.ship import check_axis

    check_axis(a.axis)
    source = build_source(a.profile, a.axis, a.duration_s, a.seed)
    if source.n_rows > P.MAX_TABLE_POINTS:
        raise InputError(f"{a.profile}: {source.n_rows} table points; the protocol's table holds at most {P.MAX_TABLE_POINTS} "
                         f"({(P.MAX_TABLE_POINTS - 1) * profile_mod.TABLE_STEP_S:g} s)")
    prof = source.whole()
    motor = plant.load_motor(a.motor_params)
    profile_mod.check_feasible(prof, lambda r: plant.max_accel_rad_s2(motor, r), where=a.profile)  # every table, model or CSV
    controller = load_controller(a.controller_params, a.gains, command_limit=plant.command_limit(motor),
                                 torque_per_command_n_m=plant.torque_per_command(motor))
    if a.send_params:
        check_link_controller(controller, a.controller_params or "controller.toml")  # the virtual device's rule too
    imu_params = imu_config.load_imu(a.imu_params) if a.imu_params else None
    return Prepared(a, np.asarray(prof.angle_rad, dtype=float), prof.duration_s, controller, imu_params)


def upload(prepared: Prepared, progress: Callable[[int, int], None] | None = None) -> Uploaded:
    """Send a prepared upload, every frame acknowledged; LinkError when the device refuses or does not answer.

    progress(points sent, points), if given, as the table goes.
    """
    a, table, controller, imu_params = prepared.settings, prepared.table_rad, prepared.controller, prepared.imu_params
    port = open_port(a.port)
    t0 = time.perf_counter()
    with DeviceClient(port, timeout_s=a.timeout_s, retries=a.retries) as dev:
        info = dev.info()
        if len(table) > info.table_capacity:
            raise LinkError(f"the profile has {len(table)} points; the device holds at most {info.table_capacity}")
        if info.status & P.ST_RUNNING:
            if not a.stop:
                raise LinkError("the device is running a profile: stop it first (--stop)")
            dev.stop()
        sent = []
        if a.send_params:
            dev.set_thresholds(controller.error_threshold_rad, controller.velocity_threshold_rad_s,
                               controller.mu1, controller.mu2, controller.command_limit)
            dev.set_gains(controller.speeds_rad_s, controller.kp_per_rad, controller.ki_per_rad_s)
            sent += ["thresholds", f"gains ({len(controller.speeds_rad_s)} points)"]
        if imu_params is not None:
            dev.set_imu(imu_params.gyro_range_dps, imu_params.accel_range_g, imu_params.odr_hz,
                        imu_params.gyro_bandwidth_hz, imu_config.accel_bandwidth_divisor(imu_params))
            sent.append("IMU settings")
        if a.telemetry_rate_hz is not None:
            dev.set_telemetry(a.telemetry_rate_hz)
            sent.append(f"telemetry {a.telemetry_rate_hz} Hz")
        crc = dev.upload_profile(table, progress=progress)
        if a.start:
            dev.start()
        retries = dev.retries_used
    return Uploaded(len(table), prepared.duration_s, crc, time.perf_counter() - t0, tuple(sent), retries, a.start)
