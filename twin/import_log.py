"""`python -m twin.import_log`: import a log recorded by other means into a hardware run folder (twin/hardware/import_log.py)."""

from twin.hardware.import_log import main

if __name__ == "__main__":
    from twin.cli import run_main

    raise SystemExit(run_main(main))
