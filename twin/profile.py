"""`python -m twin.profile`: write the 10 ms motion profile of the paper's ship model, or check and resample a CSV.

    python -m twin.profile --wave irregular --axis roll --seed 3 --out roll.csv --plot roll.png
    python -m twin.profile --input ship_log.csv --out table.csv

The numerics are twin/sea/profile.py's; this module holds the command, its
CSV files and its figure.
"""

from __future__ import annotations

from pathlib import Path

from twin.cli import Parser, seed as seed_arg
from twin.output import atomic_path, check_space, claim_file
from twin.errors import InputError
from twin.rig.plant import motor_accel_limit
from twin.runfolder import csvio, stream
from twin.sea import ship, waves
from twin.sea.profile import (TABLE_STEP_S, InMemorySource, TableSource, check_source_feasible, model_profile, model_source,
                              read_user_profile)

PLOT_MAX_ROWS = 10_000_000  # 28 h of table: more points than a figure can show, and gigabytes to hold


def check_profile_out(out: Path) -> Path:
    """The metadata path beside `out`; claim both (twin/output.py), before any work, or refuse what is not ours."""
    meta = csvio.meta_path(out)
    if out.suffix.lower() == ".json" or meta == out:
        raise InputError(f"{out}: --out names the CSV file; its metadata is written beside it as .json")
    claim_file(out)
    claim_file(meta)
    return meta


def _write(out: Path, meta_out: Path, profile_or_source) -> int:
    """The metadata, then the CSV, each complete before it is renamed into place; returns the rows written."""
    csvio.write_json(meta_out, profile_or_source.meta)
    if isinstance(profile_or_source, TableSource):
        with atomic_path(out) as tmp:
            stream.write_profile(tmp, profile_or_source)  # a piece at a time: any duration in bounded memory
        return profile_or_source.n_rows
    csvio.write_columns(out, profile_or_source.columns())
    return len(profile_or_source.time_s)


def main(argv: list[str] | None = None) -> int:
    parser = Parser(
        description="Write the 10 ms motion profile (lookup table) of the paper's ship model.",
    )
    parser.add_argument("--wave", default="regular", help="regular (eq. 14) or irregular (eq. 15); default regular")
    parser.add_argument(
        "--input", default=None, help="instead of the ship model: a CSV with time_s,angle_rad (any rate) to resample and check"
    )
    parser.add_argument("--axis", default="pitch", help="pitch (eq. 1) or roll (eq. 2); default pitch")
    parser.add_argument("--duration", type=float, default=20.0, help="seconds, default 20 (the paper's profile)")
    parser.add_argument("--seed", type=seed_arg, default=0, help="seed of the irregular phases, default 0")
    parser.add_argument("--spectrum", default=None, help=f"irregular spectrum: {' or '.join(waves.SPECTRA)} (default: waves file)")
    parser.add_argument("--ship-params", default=None, help="ship TOML file (default assets/params/ship.toml)")
    parser.add_argument("--wave-params", default=None, help="waves TOML file (default assets/params/waves.toml)")
    parser.add_argument("--out", required=True, help="CSV file to write; its metadata goes beside it as .json")
    parser.add_argument("--plot", default=None, help="also draw pitch and roll like the paper's Fig. 4/5 to this PNG")
    args = parser.parse_args(argv)
    out = Path(args.out)
    meta_out = check_profile_out(out)  # before any work
    if args.plot:
        plot = Path(args.plot)
        if plot.is_dir() or not plot.absolute().parent.is_dir() or plot.resolve() in (out.resolve(), meta_out.resolve()):
            raise InputError(f"--plot {plot}: give a PNG file path in an existing folder, apart from the profile's files")
        claim_file(plot)
        from twin.viewing import plots  # a missing matplotlib is said now, before anything is written
    if args.input:
        source = InMemorySource(read_user_profile(args.input))
    else:
        ship.check_axis(args.axis)
        source = model_source(args.axis, args.wave, args.duration, args.seed, args.ship_params, args.wave_params,
                              args.spectrum)
    check_space(out, source.n_rows * 126, f"a {source.duration_s:g} s profile")  # 126 B per row: twin.runfolder.runs
    if args.plot and source.n_rows > PLOT_MAX_ROWS:
        raise InputError(f"--plot draws at most {PLOT_MAX_ROWS} table rows ({PLOT_MAX_ROWS * TABLE_STEP_S / 3600:g} h); "
                         f"this profile has {source.n_rows}")
    check_source_feasible(source, motor_accel_limit(), where=args.input or "the profile")
    figure = None
    if args.plot and args.input:
        figure = plots.profile_figure(source.whole(), args.input)
    elif args.plot:
        other = "roll" if args.axis == "pitch" else "pitch"
        both = {
            args.axis: source.whole(),
            other: model_profile(other, args.wave, args.duration, args.seed, args.ship_params, args.wave_params, args.spectrum),
        }
        figure = plots.ship_motion_figure(both, args.wave)
    if figure is not None:
        plots.save(figure, args.plot)  # first: a plot that cannot be written leaves no profile behind
    rows = _write(out, meta_out, source)
    print(f"wrote {out} ({rows} rows, {TABLE_STEP_S * 1000:g} ms step) and {meta_out}")
    if figure is not None:
        print(f"wrote {args.plot}")
    return 0


if __name__ == "__main__":
    from twin.cli import run_main

    raise SystemExit(run_main(main))
