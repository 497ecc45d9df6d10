"""`python -m twin.capture`: capture the device's telemetry into a hardware run folder (twin/hardware/capture.py)."""

from twin.hardware.capture import main

if __name__ == "__main__":
    from twin.cli import run_main

    raise SystemExit(run_main(main))
