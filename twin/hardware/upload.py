"""Upload a motion profile and the controller parameters to the device, every frame acknowledged.

    python -m twin.upload --port /dev/ttyACM0 --profile regular
    python -m twin.upload --port /dev/pts/3 --profile ship_log.csv --imu-params imu_fitted.toml --telemetry-rate-hz 500
    python -m twin.upload --port /dev/pts/3 --profile irregular --seed 3 --duration 60 --stop

Sends, in this order: SET_THRESHOLDS (controller.toml, the command limit
from the motor), SET_GAINS (gains.toml), SET_IMU (only with --imu-params),
SET_TELEMETRY (only with --telemetry-rate-hz), then the profile's 10 ms table
as PROFILE_BEGIN, chunks of 60 points and PROFILE_END with the table's CRC.
Each command waits for its ACK and is resent (same seq) when none comes in
--timeout seconds, up to --retries times; the device answers a repeat without
executing it twice. A refusal (NACK) ends the upload with the device's reason.

Exit status: 0 done, 1 the device refused or did not answer, 2 bad input.
"""

from __future__ import annotations

import sys
import time

import numpy as np

from twin.rig import plant
from twin.sensor import imu_config
from twin.hardware import protocol as P
from twin.hardware.device import check_link_controller
from twin.sea import profile as profile_mod
from twin.rig.controller import load_controller
from twin.errors import InputError
from twin.hardware.link import DEFAULT_RETRIES, DEFAULT_TIMEOUT_S, DeviceClient, LinkError, open_port
from twin.cli import Parser, seed as seed_arg

EXIT_DEVICE = 1


def parse_args(argv):
    parser = Parser(description=__doc__.splitlines()[0])
    parser.add_argument("--port", required=True, help="device path (/dev/ttyACM0, a pty) or pyserial URL")
    parser.add_argument("--profile", required=True, help="regular, irregular, static, sweep (motor identification) or a CSV with time_s,angle_rad")
    parser.add_argument("--axis", default="pitch", help="pitch or roll, for a named profile (default pitch)")
    parser.add_argument("--duration", type=float, default=None, help="seconds of profile (default 20; a CSV's own length)")
    parser.add_argument("--seed", type=seed_arg, default=0, help="seed of an irregular profile's phases (default 0)")
    parser.add_argument("--controller-params", default=None, help="controller TOML (default assets/params/controller.toml)")
    parser.add_argument("--gains", default=None, help="gain table TOML (default assets/params/gains.toml)")
    parser.add_argument("--motor-params", default=None, help="motor TOML, for the command limit (default assets/params/motor.toml)")
    parser.add_argument("--imu-params", default=None, help="also send the MAX21100 settings of this TOML")
    parser.add_argument("--telemetry-rate-hz", type=int, default=None, help="also set the telemetry rate (dividing 10000)")
    parser.add_argument("--no-params", action="store_true", help="send the profile only")
    parser.add_argument("--stop", action="store_true", help="stop a running profile first (otherwise refused)")
    parser.add_argument("--start", action="store_true", help="START the profile after the upload")
    parser.add_argument("--timeout", type=float, default=DEFAULT_TIMEOUT_S, help=f"seconds to wait for each ACK (default {DEFAULT_TIMEOUT_S})")
    parser.add_argument("--retries", type=int, default=DEFAULT_RETRIES, help=f"resends of an unacknowledged frame (default {DEFAULT_RETRIES})")
    parser.add_argument("--quiet", action="store_true", help="no progress line")
    return parser.parse_args(argv)


def main(argv: list[str] | None = None) -> int:
    a = parse_args(argv)
    if not a.timeout > 0 or a.retries < 0:
        raise InputError("--timeout must be positive and --retries not negative")
    if a.telemetry_rate_hz is not None and (not 1 <= a.telemetry_rate_hz <= 10000 or 10000 % a.telemetry_rate_hz):
        raise InputError(f"--telemetry-rate-hz must divide 10000, got {a.telemetry_rate_hz}")
    from twin.sea.profile import build_source
    from twin.sea.ship import check_axis

    check_axis(a.axis)
    # Everything from files is read and checked before the port is touched.
    source = build_source(a.profile, a.axis, a.duration, a.seed)
    if source.n_rows > P.MAX_TABLE_POINTS:
        raise InputError(f"{a.profile}: {source.n_rows} table points; the protocol's table holds at most {P.MAX_TABLE_POINTS} "
                         f"({(P.MAX_TABLE_POINTS - 1) * profile_mod.TABLE_STEP_S:g} s)")
    prof = source.whole()
    motor = plant.load_motor(a.motor_params)
    profile_mod.check_feasible(prof, lambda r: plant.max_accel_rad_s2(motor, r), where=a.profile)  # every table, model or CSV
    controller = load_controller(a.controller_params, a.gains, command_limit=plant.command_limit(motor),
                                 torque_per_command_n_m=plant.torque_per_command(motor))
    if not a.no_params:
        check_link_controller(controller, a.controller_params or "controller.toml")  # the virtual device's rule too
    imu_params = imu_config.load_imu(a.imu_params) if a.imu_params else None
    table = np.asarray(prof.angle_rad, dtype=float)

    port = open_port(a.port)
    t0 = time.perf_counter()
    try:
        with DeviceClient(port, timeout_s=a.timeout, retries=a.retries) as dev:
            info = dev.info()
            if len(table) > info.table_capacity:
                raise LinkError(f"the profile has {len(table)} points; the device holds at most {info.table_capacity}")
            if info.status & P.ST_RUNNING:
                if not a.stop:
                    raise LinkError("the device is running a profile: stop it first (--stop)")
                dev.stop()
            sent = []
            if not a.no_params:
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
            show = None
            if not a.quiet and sys.stderr.isatty():
                show = lambda done, n: print(f"\rupload: {done}/{n} points", end="", file=sys.stderr, flush=True)  # noqa: E731
            crc = dev.upload_profile(table, progress=show)
            if show:
                print(file=sys.stderr)
            if a.start:
                dev.start()
            retries = dev.retries_used
    except LinkError as e:
        print(f"upload: {e}", file=sys.stderr)
        return EXIT_DEVICE
    wall = time.perf_counter() - t0
    print(f"uploaded {len(table)} points ({prof.duration_s:.2f} s, CRC 0x{crc:04X}) to {a.port} in {wall:.2f} s"
          + (f"; {', '.join(sent)}" if sent else "") + (f"; {retries} frames resent" if retries else "")
          + ("; started" if a.start else ""))
    return 0
