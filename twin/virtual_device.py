"""`python -m twin.virtual_device`: the twin speaking the device's protocol on a pseudo-terminal (twin/hardware/virtual_device.py)."""

from twin.hardware.virtual_device import main

if __name__ == "__main__":
    from twin.cli import run_main

    raise SystemExit(run_main(main))
