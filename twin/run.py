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
from collections.abc import Callable
from pathlib import Path

import numpy as np

from twin import csvio, euroc, groundtruth, imu, loop, metrics, plant, profile, runs, ship, stream
from twin import view as viewer  # the viewer options only; rerun loads only when one is given
from twin.chirp import CHIRP_DURATION_S, CHIRP_F0_HZ, CHIRP_F1_HZ, SWEEP_VELOCITY_RAD_S, chirp_command, sweep_angle_rad
from twin.cli import Parser, atomic_dir, check_out, check_space, seed as seed_arg
from twin.controller import SequenceController
from twin.encoder import Encoder
from twin.errors import InputError
from twin.params import as_dict
from twin.rigparams import Params, load_params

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


def build_source_of(name: str, axis: str, duration_s: float | None, seed: int, params: Params) -> profile.TableSource:
    """build_source from loaded parameters (the ship model and waves of `params`)."""
    if name in ("regular", "irregular"):
        regular, irregular = params.wave_pair()
        return profile.model_source_of(axis, name, 20.0 if duration_s is None else duration_s, seed, params.ship_of(axis),
                                       regular, irregular)
    return build_source(name, axis, duration_s, seed)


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


def synthesise_imu(trace: loop.Trace, params: imu.ImuParams, rng: np.random.Generator):
    """The MAX21100's samples from MuJoCo's accelerometer and gyro rows at 10 kHz."""
    model = imu.Max21100(params, rng, input_rate_hz=CONTROL_RATE_HZ)
    t = trace.full_time_s
    gyro, accel = trace.sensor("gyro"), trace.sensor("accel")
    chunks = [model.process(t[i : i + IMU_CHUNK_CYCLES], gyro[i : i + IMU_CHUNK_CYCLES], accel[i : i + IMU_CHUNK_CYCLES])
              for i in range(0, len(t), IMU_CHUNK_CYCLES)]
    return imu.ImuSamples.concatenate(chunks), model


def imu_outputs(model, trace: loop.Trace, params: imu.ImuParams, rng: np.random.Generator, ideal: bool, csv: bool = True):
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


IMU_CHOICES = ("default", "ideal", None)  # the MAX21100 model, every error off (--ideal-imu), no IMU (--no-imu)


@dataclasses.dataclass(frozen=True)
class RunOptions:
    """What a run is, apart from its parameters: python -m twin.run's options, or twin.simulate's arguments."""

    profile: str = "regular"
    axis: str = "pitch"
    seed: int = 0
    duration_s: float | None = None
    trace_rate_hz: int = 1000
    imu: str | None = "default"

    def check(self) -> None:
        """Each one-line refusal the command line gives."""
        ship.check_axis(self.axis)
        if self.duration_s is not None and not (np.isfinite(self.duration_s) and self.duration_s > 0):
            raise InputError(f"--duration must be a positive number of seconds, got {self.duration_s}")
        if isinstance(self.trace_rate_hz, bool) or not isinstance(self.trace_rate_hz, int) or self.trace_rate_hz <= 0 \
                or CONTROL_RATE_HZ % self.trace_rate_hz:
            raise InputError(f"--trace-rate-hz must divide {CONTROL_RATE_HZ}, got {self.trace_rate_hz}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise InputError(f"a seed is a whole number >= 0, got {self.seed!r}")
        if self.imu not in IMU_CHOICES:
            raise InputError(f"imu must be one of {IMU_CHOICES}, got {self.imu!r}")

    @property
    def no_imu(self) -> bool:
        return self.imu is None

    @property
    def ideal_imu(self) -> bool:
        return self.imu == "ideal"


def run_meta(opts: RunOptions, prof, trace, tracking, imu_meta, params: Params, controller_params, imu_params) -> dict:
    """meta.json of a run (one piece or streamed)."""
    return {
        "source": "twin",
        "axis": opts.axis,
        "profile": opts.profile,
        "seed": opts.seed,
        "duration_s": prof.duration_s,
        "open_loop": opts.profile == "chirp",
        "control_rate_hz": CONTROL_RATE_HZ,
        "trace_rate_hz": opts.trace_rate_hz,
        "finished": trace.finished,
        "cycles": trace.cycles,
        "tracking": tracking,
        "slip": {"cycles": trace.slip_cycles, "seconds": trace.slip_cycles / CONTROL_RATE_HZ},
        "saturation": {"command_cycles": trace.saturated_cycles, "imu_samples": imu_meta and imu_meta.pop("saturation")},
        "imu": imu_meta,
        "profile_meta": prof.meta,
        "params": {
            "motor": as_dict(params.motor),
            "mount": as_dict(params.mount),
            "encoder": as_dict(params.encoder),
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
    trace: loop.Trace
    meta: dict
    imu_samples: imu.ImuSamples | None
    pose: dict | None
    trace_columns: dict | None = None
    profile_columns: dict | None = None


@dataclasses.dataclass(frozen=True)
class Piece:
    """A run computed in one piece, before it is written: write(out) writes its run folder (runs.write_run)."""

    trace: loop.Trace
    meta: dict
    profile_columns: dict
    trace_columns: dict
    samples: imu.ImuSamples | None
    pose: dict | None
    write_imu: Callable[[Path], None] | None

    def write(self, out: Path, csv: bool = True) -> Path:
        return runs.write_run(out, self.meta, self.profile_columns, self.trace_columns,
                              extra_writers=[self.write_imu] if self.write_imu else [], csv=csv)


def one_piece(opts: RunOptions, params: Params, prof: profile.MotionProfile, driver, show=None, fast="auto",
              csv: bool = True) -> Piece:
    """The run with every 10 kHz row kept in memory (written by Piece.write)."""
    encoder_seed, imu_seed = np.random.SeedSequence(opts.seed).spawn(2)
    imu_params = imu.ideal(params.imu) if opts.ideal_imu else params.imu
    model = plant.build_model(opts.axis, params.motor, params.mount)
    encoder = Encoder(params.encoder, np.random.default_rng(encoder_seed))
    trace = loop.run_loop(model, driver, encoder, params.motor, CONTROL_RATE_HZ // opts.trace_rate_hz,
                          initial_angle_rad=float(prof.angle_rad[0]), progress=show, fast=fast)
    if show and sys.stderr.isatty():
        print(file=sys.stderr)
    if opts.profile == "chirp":
        reference = np.full_like(trace.time_s, np.nan)
        tracking = None
    else:
        reference = np.interp(trace.time_s, prof.time_s, prof.angle_rad)
        full_ref = np.interp(trace.full_time_s, prof.time_s, prof.angle_rad)
        tracking = metrics.tracking(trace.sensor("rotor_angle")[:, 0] - full_ref)
    imu_meta, write_imu, samples, pose = None, None, None, None
    if not opts.no_imu:
        imu_meta, write_imu, samples, pose = imu_outputs(model, trace, imu_params, np.random.default_rng(imu_seed),
                                                         opts.ideal_imu, csv)
    meta = run_meta(opts, prof, trace, tracking, imu_meta, params, params.run_controller(), imu_params)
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
    return Piece(trace, meta, prof.columns(), trace_cols, samples, pose, write_imu)


def check_table(opts: RunOptions, params: Params, source: profile.TableSource) -> None:
    """Refuse a table this rig cannot follow; every table the controller tracks (the chirp is an open-loop command)."""
    if opts.profile != "chirp":
        profile.check_source_feasible(source, lambda r: plant.max_accel_rad_s2(params.motor, r), where=opts.profile)


def make_driver(opts: RunOptions, params: Params, source: profile.TableSource, prof: profile.MotionProfile | None):
    """The sequence controller on the whole table prof, or (prof None: streamed) on its first window; or the chirp's command."""
    controller_params = params.run_controller()
    if opts.profile == "chirp":
        t = np.arange(int(round(source.duration_s * CONTROL_RATE_HZ))) / CONTROL_RATE_HZ
        return loop.CommandPlayback(chirp_command(t, duration_s=source.duration_s), controller_params.command_limit)
    if prof is None:  # the first window; stream.write_streamed slides it along
        return SequenceController(controller_params, source.rows(0, stream.WINDOW_STEPS).angle_rad, n_steps=source.n_rows)
    return SequenceController(controller_params, prof.angle_rad)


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
    opts = RunOptions(args.profile, args.axis, args.seed, args.duration, args.trace_rate_hz,
                      None if args.no_imu else "ideal" if args.ideal_imu else "default")
    opts.check()
    viewer.check_viewer_args(args)
    # The ship model and waves are read only for the profiles made from them.
    params = load_params(args.motor_params, args.mount_params, args.encoder_params, args.controller_params, args.gains,
                         args.imu_params, args.ship_params, args.wave_params, sea=args.profile in profile.PROFILE_KINDS,
                         axes=(args.axis,))
    recorder = []
    result = execute(opts, params, args.out, csv=csv, stream_run=args.stream, quiet=args.quiet,
                     fast=False if args.python_loop else "auto",
                     on_start=lambda: recorder.append(viewer.start_recorder(args)))  # loads rerun beside the run
    out, trace, meta = result.out, result.trace, result.meta
    tracking = meta["tracking"]
    print(f"wrote {out}  ({trace.cycles} cycles at 10 kHz in {trace.wall_s:.2f} s)")
    sat = {k: v for k, v in (meta["saturation"]["imu_samples"] or {}).items() if v}
    if sat:
        print("IMU saturated samples: " + ", ".join(f"{k} {v}" for k, v in sat.items()))
    if tracking is not None:
        print(f"{args.axis} {args.profile}: {metrics.table_iii_row(tracking)}")
        print(f"schedule slip: {trace.slip_cycles} cycles ({trace.slip_cycles / CONTROL_RATE_HZ * 1000:.1f} ms)"
              + ("" if trace.finished else "; the profile did NOT finish within twice its length"))
    if recorder and recorder[0] is not None:  # None without --rrd/--spawn/--serve
        recorder[0].record([out])
    return result


def execute(opts: RunOptions, params: Params, out: str | Path | None = None, csv: bool = True, stream_run: bool = False,
            quiet: bool = True, fast="auto", on_start: Callable[[], None] | None = None) -> RunResult:
    """A run of these options and parameters, written to out (default runs/PROFILE_AXIS_sSEED): python -m twin.run's work.

    Every refusal (the output, the free space, the table) comes before any
    work; on_start is called once they have passed, as the simulation starts.
    A run longer than stream.STREAM_ABOVE_S, or any with stream_run, is
    streamed to disk with bounded memory.
    """
    opts.check()
    source = build_source_of(opts.profile, opts.axis, opts.duration_s, opts.seed, params)
    streamed = stream_run or source.duration_s > stream.STREAM_ABOVE_S
    name = Path(opts.profile).stem if opts.profile not in NAMED_PROFILES else opts.profile
    out = check_out(Path(out) if out else Path("runs") / f"{name}_{opts.axis}_s{opts.seed}")  # before any work
    check_space(out, runs.run_bytes(source.duration_s, opts.trace_rate_hz, not opts.no_imu), f"a {source.duration_s:g} s run")
    check_table(opts, params, source)
    if on_start is not None:
        on_start()
    show = None if quiet else loop.progress_printer("twin.run", time.perf_counter())
    prof = None if streamed else source.whole()  # streamed, the table is computed a window at a time (twin/stream.py)
    driver = make_driver(opts, params, source, prof)
    if not streamed:
        piece = one_piece(opts, params, prof, driver, show, fast, csv)
        piece.write(out, csv)
        return RunResult(out, piece.trace, piece.meta, piece.samples, piece.pose, piece.trace_columns, piece.profile_columns)
    # Long runs: each second written as it is simulated (twin/stream.py), so memory stays bounded.
    encoder_seed, imu_seed = np.random.SeedSequence(opts.seed).spawn(2)
    imu_params = imu.ideal(params.imu) if opts.ideal_imu else params.imu
    model = plant.build_model(opts.axis, params.motor, params.mount)
    encoder = Encoder(params.encoder, np.random.default_rng(encoder_seed))
    with atomic_dir(out) as tmp:
        trace, tracking, imu_meta = stream.write_streamed(
            tmp, model, driver, encoder, params.motor, CONTROL_RATE_HZ // opts.trace_rate_hz,
            float(source.rows(0, 1).angle_rad[0]), source, None if opts.no_imu else imu_params,
            np.random.default_rng(imu_seed), opts.ideal_imu, CONTROL_RATE_HZ, show, fast)
        meta = run_meta(opts, source, trace, tracking, imu_meta, params, params.run_controller(), imu_params)
        stream.write_profile(tmp / "profile.csv", source)
        csvio.write_json(tmp / "meta.json", meta)
    if show and sys.stderr.isatty():
        print(file=sys.stderr)
    return RunResult(out, trace, meta, None, None)


if __name__ == "__main__":
    from twin.cli import run_main

    raise SystemExit(run_main(main))
