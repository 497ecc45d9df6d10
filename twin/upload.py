"""`python -m twin.upload`: upload a motion profile and the controller parameters to the device (twin/hardware/upload.py)."""

from twin.hardware.upload import main

if __name__ == "__main__":
    from twin.cli import run_main

    raise SystemExit(run_main(main))
