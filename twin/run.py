"""`python -m twin.run`: one twin run of the simulator, written as a run folder.

    python -m twin.run --profile regular                  # pitch, 20 s, seed 0 -> runs/regular_pitch_s0
    python -m twin.run --profile irregular --axis roll --seed 3 --out runs/x
    python -m twin.run --profile ship_log.csv             # any time_s,angle_rad CSV
    python -m twin.run --profile chirp                    # open-loop 1-10 Hz sweep (identification)

Prints the tracking metrics in the form of the paper's Table III and the
final schedule slip.
"""

from __future__ import annotations

import dataclasses
import sys
import time
from pathlib import Path

import numpy as np

from twin import csvio, euroc, groundtruth, imu, metrics, plant, profile, runs, ship, simulate, stream
from twin import view as viewer  # the viewer options only; rerun loads only when one is given
from twin.chirp import CHIRP_DURATION_S, CHIRP_F0_HZ, CHIRP_F1_HZ, SWEEP_VELOCITY_RAD_S, chirp_command, sweep_angle_rad
from twin.cli import Parser, atomic_dir, check_out, check_space, seed as seed_arg
from twin.controller import SequenceController, load_controller
from twin.encoder import Encoder, load_encoder
from twin.errors import InputError
from twin.params import as_dict

NAMED_PROFILES = ("regular", "irregular", "static", "chirp", "sweep")
CONTROL_RATE_HZ = 10000  # section V


def build_profile(name: str, axis: str, duration_s: float | None, seed: int, waves_path=None, ship_path=None) -> profile.MotionProfile:
    """The named profile, or a user CSV resampled and checked against the motor."""
    return build_source(name, axis, duration_s, seed, waves_path, ship_path).whole()


def build_source(name: str, axis: str, duration_s: float | None, seed: int, waves_path=None, ship_path=None) -> profile.TableSource:
    """build_profile's table as a TableSource: the model and static tables are computed a window at a time when streamed."""
    if name in ("regular", "irregular"):
        return profile.model_source(axis, name, 20.0 if duration_s is None else duration_s, seed, ship_path, waves_path)
    if name in ("static", "chirp"):
        return profile.ZeroSource(profile.table_rows(20.0 if duration_s is None else duration_s), {"source": name})
    return profile.InMemorySource(_profile_in_memory(name, duration_s))


def _profile_in_memory(name: str, duration_s: float | None) -> profile.MotionProfile:
    if name == "sweep":  # the closed-loop identification sweep (twin/chirp.py), tracked by the controller
        duration = CHIRP_DURATION_S if duration_s is None else duration_s
        t = profile.table_times(duration)
        prof = profile.from_samples(t, sweep_angle_rad(t, duration), source="sweep")
        return profile.MotionProfile(prof.time_s, prof.angle_rad, prof.rate_rad_s, prof.accel_rad_s2,
                                     meta={"source": "sweep", "law": "twin.chirp.sweep_angle_rad", "f0_hz": CHIRP_F0_HZ,
                                           "f1_hz": CHIRP_F1_HZ, "velocity_rad_s": SWEEP_VELOCITY_RAD_S})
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


IMU_CHUNK_CYCLES = 10000  # feed the IMU model 1 s at a time (its per-call cost is ~0.1 ms)


def synthesise_imu(trace: simulate.Trace, params: imu.ImuParams, rng: np.random.Generator):
    """The MAX21100's samples from MuJoCo's accelerometer and gyro rows at 10 kHz."""
    model = imu.Max21100(params, rng, input_rate_hz=CONTROL_RATE_HZ)
    t = trace.full_time_s
    gyro, accel = trace.sensor("gyro"), trace.sensor("accel")
    chunks = [model.process(t[i : i + IMU_CHUNK_CYCLES], gyro[i : i + IMU_CHUNK_CYCLES], accel[i : i + IMU_CHUNK_CYCLES])
              for i in range(0, len(t), IMU_CHUNK_CYCLES)]
    return imu.ImuSamples.concatenate(chunks), model


def imu_outputs(model, trace: simulate.Trace, params: imu.ImuParams, rng: np.random.Generator, ideal: bool, csv: bool = True):
    """The IMU's samples and ground truth: (meta.json's "imu" entry, a writer of the mav0 files, the samples, the pose)."""
    samples, imu_model = synthesise_imu(trace, params, rng)
    frame = groundtruth.hinge_frame(model)
    # The rotor's angle and rate at the IMU's own sample times (linear between 10 kHz rows).
    full_t = trace.full_time_s
    pose = groundtruth.imu_pose(
        frame,
        np.interp(samples.time_s, full_t, trace.sensor("rotor_angle")[:, 0]),
        np.interp(samples.time_s, full_t, trace.sensor("rotor_rate")[:, 0]),
    )
    meta = {
        "ideal": ideal,
        "samples": len(samples),
        "T_BS": frame["T_BS"],
        "drawn_errors": imu_model.drawn_errors(),
        "saturation": euroc.saturation_counts(samples),
    }
    return meta, lambda tmp: euroc.write_imu(tmp, samples, params, frame["T_BS"], pose, csv), samples, pose


def parse_args(argv):
    parser = Parser(prog="python -m twin.run", description=__doc__.splitlines()[0])
    parser.add_argument("--profile", default="regular", help="regular, irregular, static, chirp (open-loop command sweep), sweep (closed-loop angle sweep) or a CSV with time_s,angle_rad (default regular)")
    parser.add_argument("--axis", default="pitch", help="pitch (IMU y on the motor axis) or roll (IMU x on it); default pitch")
    parser.add_argument("--duration", type=float, default=None, help="seconds (default 20; a CSV profile's own length)")
    parser.add_argument("--seed", type=seed_arg, default=0, help="seed of every random draw (irregular phases, encoder noise); default 0")
    parser.add_argument("--out", default=None, help="run folder to write (default runs/PROFILE_AXIS_sSEED)")
    parser.add_argument("--trace-rate-hz", type=int, default=1000, help="rows per second in trace.csv, dividing 10000 (default 1000)")
    parser.add_argument("--wave-params", default=None, help="waves TOML (default assets/params/waves.toml)")
    parser.add_argument("--ship-params", default=None, help="ship TOML (default assets/params/ship.toml)")
    parser.add_argument("--motor-params", default=None, help="motor TOML (default assets/params/motor.toml)")
    parser.add_argument("--mount-params", default=None, help="mount TOML (default assets/params/mount.toml)")
    parser.add_argument("--encoder-params", default=None, help="encoder TOML (default assets/params/encoder.toml)")
    parser.add_argument("--controller-params", default=None, help="controller TOML (default assets/params/controller.toml)")
    parser.add_argument("--gains", default=None, help="gain table TOML (default assets/params/gains.toml)")
    parser.add_argument("--imu-params", default=None, help="MAX21100 TOML (default assets/params/imu.toml; tools/allan.py writes one)")
    parser.add_argument("--ideal-imu", action="store_true", help="every IMU error off: the exact MuJoCo readings at the output rate")
    parser.add_argument("--no-imu", action="store_true", help="write no IMU files (tracking only)")
    parser.add_argument("--quiet", action="store_true", help="no progress line")
    parser.add_argument("--stream", action="store_true",
                        help=f"write the files as the run goes, with bounded memory (automatic above {stream.STREAM_ABOVE_S:.0f} s)")
    parser.add_argument("--python-loop", action="store_true",
                        help="run the pure-Python reference loop instead of the compiled one (same results, about 2x slower)")
    viewer.add_viewer_args(parser)
    return parser.parse_args(argv)


def run_meta(args, prof, trace, tracking, imu_meta, motor, mount, encoder_params, controller_params, imu_params) -> dict:
    """meta.json of a run (one piece or streamed)."""
    return {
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
        "saturation": {"command_cycles": trace.saturated_cycles, "imu_samples": imu_meta and imu_meta.pop("saturation")},
        "imu": imu_meta,
        "profile_meta": prof.meta,
        "params": {
            "motor": as_dict(motor),
            "mount": as_dict(mount),
            "encoder": as_dict(encoder_params),
            "controller": as_dict(controller_params),
            "imu": as_dict(imu_params),
        },
        "versions": runs.versions(),
        "git_revision": runs.git_revision(),
    }


@dataclasses.dataclass
class RunResult:
    """What :func:`run` wrote, with the IMU's samples and pose as written (None when streamed or --no-imu),
    and the columns of trace.csv and profile.csv (None when streamed), whether or not they were written."""

    out: Path
    trace: simulate.Trace
    meta: dict
    imu_samples: imu.ImuSamples | None
    pose: dict | None
    trace_columns: dict | None = None
    profile_columns: dict | None = None


def _run_in_one_piece(args, out, prof, model, driver, encoder, motor, trace_every, show, fast, imu_params, imu_seed, mount,
                      encoder_params, controller_params, csv=True):
    """The run with every 10 kHz row kept in memory, written at the end. Returns (trace, meta, samples, pose, trace columns)."""
    trace = simulate.run_loop(model, driver, encoder, motor, trace_every, initial_angle_rad=float(prof.angle_rad[0]), progress=show,
                              fast=fast)
    if show and sys.stderr.isatty():
        print(file=sys.stderr)
    if args.profile == "chirp":
        reference = np.full_like(trace.time_s, np.nan)
        tracking = None
    else:
        reference = np.interp(trace.time_s, prof.time_s, prof.angle_rad)
        full_ref = np.interp(trace.full_time_s, prof.time_s, prof.angle_rad)
        tracking = metrics.tracking(trace.sensor("rotor_angle")[:, 0] - full_ref)
    imu_meta, extra_writers, samples, pose = None, [], None, None
    if not args.no_imu:
        imu_meta, write_imu, samples, pose = imu_outputs(model, trace, imu_params, np.random.default_rng(imu_seed), args.ideal_imu, csv)
        extra_writers.append(write_imu)
    meta = run_meta(args, prof, trace, tracking, imu_meta, motor, mount, encoder_params, controller_params, imu_params)
    trace_cols = {
        "time_s": trace.time_s,
        "reference_rad": reference,
        "target_rad": trace.column("target_rad"),
        "step_index": np.where(trace.column("step_index") < 0, np.nan, trace.column("step_index")),
        "encoder_rad": trace.column("encoder_rad"),
        "angle_rad": trace.column("angle_rad"),
        "rate_rad_s": trace.column("rate_rad_s"),
        "command": trace.column("command"),
    }
    runs.write_run(out, meta, prof.columns(), trace_cols, extra_writers=extra_writers, csv=csv)
    return trace, meta, samples, pose, trace_cols


def main(argv: list[str] | None = None) -> int:
    run(argv)
    return 0


def run(argv: list[str] | None = None, csv: bool = True) -> RunResult:
    """`python -m twin.run` with these arguments; returns what it wrote (twin.dataset uses the samples).

    csv=False (twin.dataset, which keeps the rows in Parquet) writes meta.json
    and sensor.yaml only and returns the rows; a streamed run writes its CSV
    files whatever csv says, since it keeps no rows to return.
    """
    args = parse_args(argv)
    ship.check_axis(args.axis)
    if args.duration is not None and not (np.isfinite(args.duration) and args.duration > 0):
        raise InputError(f"--duration must be a positive number of seconds, got {args.duration}")
    if args.trace_rate_hz <= 0 or CONTROL_RATE_HZ % args.trace_rate_hz:
        raise InputError(f"--trace-rate-hz must divide {CONTROL_RATE_HZ}, got {args.trace_rate_hz}")
    viewer.check_viewer_args(args)
    # One seed, independent streams: the encoder's draws and the IMU's do not shift each other.
    encoder_seed, imu_seed = np.random.SeedSequence(args.seed).spawn(2)
    imu_params = imu.load_imu(args.imu_params)
    if args.ideal_imu:
        imu_params = imu.ideal(imu_params)
    motor = plant.load_motor(args.motor_params)
    mount = plant.load_mount(args.mount_params)
    encoder_params = load_encoder(args.encoder_params)
    controller_params = load_controller(args.controller_params, args.gains, command_limit=plant.command_limit(motor))
    source = build_source(args.profile, args.axis, args.duration, args.seed, args.wave_params, args.ship_params)
    streamed = args.stream or source.duration_s > stream.STREAM_ABOVE_S
    # Streamed, the table is computed a window at a time (twin/stream.py); in one piece it is held whole.
    prof = source if streamed else source.whole()
    name = Path(args.profile).stem if args.profile not in NAMED_PROFILES else args.profile
    out = check_out(Path(args.out) if args.out else Path("runs") / f"{name}_{args.axis}_s{args.seed}")  # before any work
    check_space(out, runs.run_bytes(source.duration_s, args.trace_rate_hz, not args.no_imu), f"a {source.duration_s:g} s run")
    if args.profile != "chirp":  # every table the controller tracks (the chirp is an open-loop command, no table)
        profile.check_source_feasible(source, lambda r: plant.max_accel_rad_s2(motor, r), where=args.profile)
    model = plant.build_model(args.axis, motor, mount)
    encoder = Encoder(encoder_params, np.random.default_rng(encoder_seed))
    trace_every = CONTROL_RATE_HZ // args.trace_rate_hz
    recorder = viewer.start_recorder(args)  # None without --rrd/--spawn/--serve; loads rerun beside the run
    t_start = time.perf_counter()
    show = None if args.quiet else simulate.progress_printer("twin.run", t_start)
    if args.profile == "chirp":
        t = np.arange(int(round(prof.duration_s * CONTROL_RATE_HZ))) / CONTROL_RATE_HZ
        driver = simulate.CommandPlayback(chirp_command(t, duration_s=prof.duration_s), controller_params.command_limit)
    elif streamed:  # the first window; stream.write_streamed slides it along
        driver = SequenceController(controller_params, source.rows(0, stream.WINDOW_STEPS).angle_rad, n_steps=source.n_rows)
    else:
        driver = SequenceController(controller_params, prof.angle_rad)
    fast = False if args.python_loop else "auto"
    samples = pose = trace_cols = None
    if streamed:
        # Long runs: each second written as it is simulated (twin/stream.py), so memory stays bounded.
        with atomic_dir(out) as tmp:
            trace, tracking, imu_meta = stream.write_streamed(
                tmp, model, driver, encoder, motor, trace_every, float(source.rows(0, 1).angle_rad[0]), source,
                None if args.no_imu else imu_params, np.random.default_rng(imu_seed), args.ideal_imu, CONTROL_RATE_HZ, show, fast)
            meta = run_meta(args, source, trace, tracking, imu_meta, motor, mount, encoder_params, controller_params, imu_params)
            stream.write_profile(tmp / "profile.csv", source)
            csvio.write_json(tmp / "meta.json", meta)
        if show and sys.stderr.isatty():
            print(file=sys.stderr)
    else:
        trace, meta, samples, pose, trace_cols = _run_in_one_piece(args, out, prof, model, driver, encoder, motor, trace_every, show,
                                                                   fast, imu_params, imu_seed, mount, encoder_params, controller_params, csv)
        tracking = meta["tracking"]
    print(f"wrote {out}  ({trace.cycles} cycles at 10 kHz in {trace.wall_s:.2f} s)")
    sat = {k: v for k, v in (meta["saturation"]["imu_samples"] or {}).items() if v}
    if sat:
        print("IMU saturated samples: " + ", ".join(f"{k} {v}" for k, v in sat.items()))
    if tracking is not None:
        print(f"{args.axis} {args.profile}: {metrics.table_iii_row(tracking)}")
        print(f"schedule slip: {trace.slip_cycles} cycles ({trace.slip_cycles / CONTROL_RATE_HZ * 1000:.1f} ms)"
              + ("" if trace.finished else "; the profile did NOT finish within twice its length"))
    if recorder is not None:
        recorder.record([out])
    return RunResult(out, trace, meta, samples, pose, trace_cols, None if streamed else prof.columns())


if __name__ == "__main__":
    from twin.cli import run_main

    raise SystemExit(run_main(main))
