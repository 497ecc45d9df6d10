"""`python -m twin.export`: a run folder as ROS 2 MCAP or as a MATLAB .mat file (docs/exports.md) (twin/data/export.py)."""

from twin.data.export import main

if __name__ == "__main__":
    from twin.cli import run_main

    raise SystemExit(run_main(main))
