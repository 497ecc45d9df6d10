"""`python -m twin.run`: one twin run of the simulator, written as a run folder.

    python -m twin.run --profile regular                  # pitch, 20 s, seed 0 -> runs/regular_pitch_s0
    python -m twin.run --profile irregular --axis roll --seed 3 --out runs/x
    python -m twin.run --profile ship_log.csv             # any time_s,angle_rad CSV
    python -m twin.run --profile chirp                    # open-loop 1-10 Hz sweep (identification)

Prints the tracking metrics in the form of the paper's Table III and the
final schedule slip.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from twin import csvio, metrics, plant, profile, runs, ship, simulate
from twin.chirp import chirp_command
from twin.controller import SequenceController, load_controller
from twin.encoder import Encoder, load_encoder
from twin.errors import InputError
from twin.params import as_dict

NAMED_PROFILES = ("regular", "irregular", "static", "chirp")
CONTROL_RATE_HZ = 10000  # section V


def build_profile(name: str, axis: str, duration_s: float | None, seed: int) -> profile.MotionProfile:
    """The named profile, or a user CSV resampled and checked against the motor."""
    if name in ("regular", "irregular"):
        return profile.model_profile(axis, name, 20.0 if duration_s is None else duration_s, seed)
    if name in ("static", "chirp"):
        t = profile.table_times(20.0 if duration_s is None else duration_s)
        zeros = np.zeros_like(t)
        return profile.MotionProfile(t, zeros, zeros, zeros, meta={"source": name})
    if not name.lower().endswith(".csv") and not Path(name).exists():
        raise InputError(f"unknown profile '{name}': use {', '.join(NAMED_PROFILES)} or a CSV file")
    prof = csvio.read_user_profile(name)
    if duration_s is not None:
        keep = prof.time_s <= duration_s + 1e-9
        if keep.sum() < 2:
            raise InputError(f"--duration {duration_s} s keeps less than one table step of {name}")
        prof = profile.MotionProfile(
            prof.time_s[keep], prof.angle_rad[keep], prof.rate_rad_s[keep], prof.accel_rad_s2[keep], meta=prof.meta
        )
    return prof


def parse_args(argv):
    parser = argparse.ArgumentParser(prog="python -m twin.run", description=__doc__.splitlines()[0])
    parser.add_argument("--profile", default="regular", help="regular, irregular, static, chirp or a CSV with time_s,angle_rad (default regular)")
    parser.add_argument("--axis", default="pitch", help="pitch (IMU y on the motor axis) or roll (IMU x on it); default pitch")
    parser.add_argument("--duration", type=float, default=None, help="seconds (default 20; a CSV profile's own length)")
    parser.add_argument("--seed", type=int, default=0, help="seed of every random draw (irregular phases, encoder noise); default 0")
    parser.add_argument("--out", default=None, help="run folder to write (default runs/PROFILE_AXIS_sSEED)")
    parser.add_argument("--trace-rate-hz", type=int, default=1000, help="rows per second in trace.csv, dividing 10000 (default 1000)")
    parser.add_argument("--motor-params", default=None, help="motor TOML (default assets/params/motor.toml)")
    parser.add_argument("--mount-params", default=None, help="mount TOML (default assets/params/mount.toml)")
    parser.add_argument("--encoder-params", default=None, help="encoder TOML (default assets/params/encoder.toml)")
    parser.add_argument("--controller-params", default=None, help="controller TOML (default assets/params/controller.toml)")
    parser.add_argument("--gains", default=None, help="gain table TOML (default assets/params/gains.toml)")
    parser.add_argument("--quiet", action="store_true", help="no progress line")
    return parser.parse_args(argv)


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    ship.check_axis(args.axis)
    if args.duration is not None and not (np.isfinite(args.duration) and args.duration > 0):
        raise InputError(f"--duration must be a positive number of seconds, got {args.duration}")
    if args.trace_rate_hz <= 0 or CONTROL_RATE_HZ % args.trace_rate_hz:
        raise InputError(f"--trace-rate-hz must divide {CONTROL_RATE_HZ}, got {args.trace_rate_hz}")
    rng = np.random.default_rng(args.seed)
    motor = plant.load_motor(args.motor_params)
    mount = plant.load_mount(args.mount_params)
    encoder_params = load_encoder(args.encoder_params)
    controller_params = load_controller(args.controller_params, args.gains, command_limit=plant.command_limit(motor))
    prof = build_profile(args.profile, args.axis, args.duration, args.seed)
    name = Path(args.profile).stem if args.profile not in NAMED_PROFILES else args.profile
    out = Path(args.out) if args.out else Path("runs") / f"{name}_{args.axis}_s{args.seed}"
    if prof.meta.get("source") == "user-csv":
        profile.check_feasible(prof, lambda r: plant.max_accel_rad_s2(motor, r), where=args.profile)
    model = plant.build_model(args.axis, motor, mount)
    # The encoder's noise draws come after the profile's from the same seeded generator.
    encoder = Encoder(encoder_params, rng)
    trace_every = CONTROL_RATE_HZ // args.trace_rate_hz
    t_start = time.perf_counter()
    show = None if args.quiet else simulate.progress_printer("twin.run", t_start)
    if args.profile == "chirp":
        t = np.arange(int(round(prof.duration_s * CONTROL_RATE_HZ))) / CONTROL_RATE_HZ
        trace = simulate.open_loop(model, chirp_command(t, duration_s=prof.duration_s), encoder, motor, trace_every, show)
        reference = np.full_like(trace.time_s, np.nan)
        tracking = None
    else:
        controller = SequenceController(controller_params, prof.angle_rad)
        trace = simulate.closed_loop(model, controller, encoder, motor, trace_every, initial_angle_rad=float(prof.angle_rad[0]), progress=show)
        reference = np.interp(trace.time_s, prof.time_s, prof.angle_rad)
        full_ref = np.interp(trace.full_time_s, prof.time_s, prof.angle_rad)
        tracking = metrics.tracking(trace.full_angle_rad - full_ref)
    if show and sys.stderr.isatty():
        print(file=sys.stderr)
    meta = {
        "source": "twin",
        "axis": args.axis,
        "profile": args.profile,
        "seed": args.seed,
        "duration_s": prof.duration_s,
        "open_loop": args.profile == "chirp",
        "control_rate_hz": CONTROL_RATE_HZ,
        "trace_rate_hz": args.trace_rate_hz,
        "finished": trace.finished,
        "cycles": trace.cycles,
        "tracking": tracking,
        "slip": {"cycles": trace.slip_cycles, "seconds": trace.slip_cycles / CONTROL_RATE_HZ},
        "saturation": {"command_cycles": trace.saturated_cycles},
        "wall_s": round(trace.wall_s, 3),
        "profile_meta": prof.meta,
        "params": {
            "motor": as_dict(motor),
            "mount": as_dict(mount),
            "encoder": as_dict(encoder_params),
            "controller": as_dict(controller_params),
        },
        "versions": runs.versions(),
        "git_revision": runs.git_revision(),
    }
    trace_cols = {
        "time_s": trace.time_s,
        "reference_rad": reference,
        "target_rad": trace.target_rad,
        "step_index": trace.step_index.astype(float) if args.profile != "chirp" else np.full_like(trace.time_s, np.nan),
        "encoder_rad": trace.encoder_rad,
        "angle_rad": trace.angle_rad,
        "rate_rad_s": trace.rate_rad_s,
        "command": trace.command,
    }
    runs.write_run(out, meta, prof.columns(), trace_cols)
    print(f"wrote {out}  ({trace.cycles} cycles at 10 kHz in {trace.wall_s:.2f} s)")
    if tracking is not None:
        print(f"{args.axis} {args.profile}: {metrics.table_iii_row(tracking)}")
        print(f"schedule slip: {trace.slip_cycles} cycles ({trace.slip_cycles / CONTROL_RATE_HZ * 1000:.1f} ms)"
              + ("" if trace.finished else "; the profile did NOT finish within twice its length"))
    return 0


if __name__ == "__main__":
    from twin.cli import run_main

    raise SystemExit(run_main(main))
