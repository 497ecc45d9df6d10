"""Issue 33: the virtual device's captures pass against the twin on every experiment the verdict is calibrated for.

The "hardware" is the twin behind a real pty (tests/test_virtual_device.py's ThreadDevice) with a seed of its own
(another encoder's noise, another MAX21100), as a second rig of the same model is: each of the six experiments
of assets/params/compare.toml (the four Table III profiles, static, the sweep) is uploaded and captured for its
20 s on a device of its own, started from rest as a rig is at power-up, and judged by python -m
twin.compare against a plain twin run of the same profile. With the limits calibrated from the twin's own
spread, each verdict passes; every check that applies is judged (the noise densities on the static run only).
"""

from __future__ import annotations

import json

import pytest

from twin import compare
from twin import run as twin_run
from twin.cli import run_main
from twin.validation import comparison

from test_start_offset import SPEED, _capture
from test_virtual_device import ThreadDevice

DEVICE_SEED = 7  # the twin runs are seed 0's: another rig of the same model
EXPERIMENTS = {"pitch": ("regular", "irregular", "static", "sweep"), "roll": ("regular", "irregular")}
DURATION_S = 20.0  # the limits' runs are 20 s (twin.compare_limits)


@pytest.fixture(scope="module")
def captured(tmp_path_factory):
    root = tmp_path_factory.mktemp("verdict_device")
    for axis, profiles in EXPERIMENTS.items():
        for profile in profiles:
            # A fresh device each: its capture is then the same bytes every time. Chained on one device with
            # --preposition (tests/test_start_offset.py holds that), the state the rotor starts from depends on
            # the wall-clock time the host takes between the hold and the start, and so does the verdict.
            dev = ThreadDevice(None, "--seed", str(DEVICE_SEED), "--axis", axis, speed=SPEED)
            try:
                _upload_axis(dev.path, profile, axis)
                _capture(dev.path, root / f"hw_{profile}_{axis}", profile, DURATION_S, "--axis", axis)
            finally:
                dev.stop()
        for profile in profiles:
            assert run_main(twin_run.main, ["--profile", profile, "--axis", axis, "--out", str(root / f"twin_{profile}_{axis}"),
                                            "--quiet"]) == 0
    return root


def _upload_axis(port: str, profile: str, axis: str) -> None:
    from twin import upload

    assert upload.main(["--port", port, "--profile", profile, "--axis", axis, "--duration", str(DURATION_S), "--quiet"]) == 0


@pytest.mark.slow
@pytest.mark.parametrize("axis,profile", [(a, p) for a, ps in EXPERIMENTS.items() for p in ps])
def test_the_virtual_device_passes_against_the_twin(captured, axis, profile, capsys):
    out = captured / f"cmp_{profile}_{axis}"
    capsys.readouterr()
    assert run_main(compare.main, [str(captured / f"hw_{profile}_{axis}"), str(captured / f"twin_{profile}_{axis}"),
                                   "--out", str(out)]) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    v = metrics["verdict"]
    assert v["experiment"] == f"{profile}_{axis}"
    assert v["passed"], {n: c for n, c in v["checks"].items() if not c["passed"]}
    assert metrics["tracking_error_source"].startswith("encoder_rad")  # a capture has no true angle
    assert ("noise_density_ratio" in v["checks"]) == (profile == "static")
    assert ("abs_lag_s" in v["checks"]) == (profile != "static") and "angle_residual_rms_rad" in v["checks"]
    assert set(v["checks"]) | set(v["skipped"]) == set(comparison.CHECKS)
