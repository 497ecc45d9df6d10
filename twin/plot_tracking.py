"""Draw the tracking of one or more run folders like the paper's Figs. 10 and 11.

    python -m twin.plot_tracking runs/regular_pitch_s0 runs/regular_roll_s0 --out docs/fig10_tracking_regular.png
"""

from __future__ import annotations

from pathlib import Path


from twin.rig import metrics
from twin.csvread import read_columns
from twin.cli import Parser, run_main
from twin.errors import InputError
from twin.runfolder.runs import read_meta
from twin.output import claim_file


def main(argv=None) -> int:
    parser = Parser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", help="run folders (twin or hardware)")
    parser.add_argument("--out", required=True, help="PNG file to write")
    parser.add_argument("--title", default="Tracking of the motion profile")
    args = parser.parse_args(argv)
    claim_file(args.out, inputs=args.runs)  # before the runs are read: a file of the user's there is refused
    from twin.viewing import plots  # and a missing [plot] extra said now

    panels = []
    for run in args.runs:
        meta = read_meta(run)
        cols = read_columns(Path(run) / "trace.csv", ("time_s", "reference_rad", "angle_rad"))
        if not (cols["reference_rad"] == cols["reference_rad"]).all():
            raise InputError(f"{run}: trace.csv has no reference (an open-loop run?)")
        m = metrics.tracking(cols["angle_rad"] - cols["reference_rad"])
        label = f"{meta.get('axis')} {meta.get('profile')} ({meta.get('source')}): MAXE {m['maxe_rad']:.4f} rad"
        panels.append({"label": label, **cols})
    plots.save(plots.tracking_figure(panels, args.title), args.out)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(run_main(main))
