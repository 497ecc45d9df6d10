"""Draw the tracking of one or more run folders like the paper's Figs. 10 and 11.

    python tools/plot_tracking.py runs/regular_pitch_s0 runs/regular_roll_s0 --out docs/fig10_tracking_regular.png
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from twin import csvio, metrics  # noqa: E402
from twin.cli import Parser, run_main  # noqa: E402
from twin.errors import InputError  # noqa: E402
from twin.runs import read_meta  # noqa: E402


def main(argv=None) -> int:
    parser = Parser(prog="tools/plot_tracking.py", description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", help="run folders (twin or hardware)")
    parser.add_argument("--out", required=True, help="PNG file to write")
    parser.add_argument("--title", default="Tracking of the motion profile")
    args = parser.parse_args(argv)
    panels = []
    for run in args.runs:
        meta = read_meta(run)
        cols = csvio.read_columns(Path(run) / "trace.csv", ("time_s", "reference_rad", "angle_rad"))
        if not (cols["reference_rad"] == cols["reference_rad"]).all():
            raise InputError(f"{run}: trace.csv has no reference (an open-loop run?)")
        m = metrics.tracking(cols["angle_rad"] - cols["reference_rad"])
        label = f"{meta.get('axis')} {meta.get('profile')} ({meta.get('source')}): MAXE {m['maxe_rad']:.4f} rad"
        panels.append({"label": label, **cols})
    from twin import plots

    plots.save(plots.tracking_figure(panels, args.title), args.out)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(run_main(main))
