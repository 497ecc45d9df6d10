"""The Table III friction fit (twin/validation/table3.py, python -m twin.table3_fit): recovery of a known friction, the ensemble against twin.run."""

import json

import pytest

from twin import run as twin_run
from twin.validation import table3
from twin.cli import run_main
from twin.params import default_path, set_keys
from twin.table3_fit import main as fit_main


@pytest.mark.slow
def test_ensemble_of_one_is_twin_run(tmp_path):
    # One repeat of seed 0 is exactly `python -m twin.run --profile regular` on the same rig (the other path to Table III's
    # metrics): read as the rig logged it, its meta.json's tracking_as_logged.
    rows = table3.ensemble_rows(1.0e-3, [("regular", "pitch")], repeats=1)
    motor = tmp_path / "motor.toml"
    motor.write_text(set_keys(default_path("motor").read_text(), {"coulomb_friction_n_m": "1.0e-3",
                                                                  "cogging_amplitude_n_m": repr(table3.COGGING_N_M)}, "motor.toml"))
    encoder = tmp_path / "encoder.toml"
    encoder.write_text(set_keys(default_path("encoder").read_text(), {"noise_rms_rad": repr(table3.ENCODER_NOISE_RAD)}, "encoder.toml"))
    twin_run.main(["--profile", "regular", "--axis", "pitch", "--no-imu", "--quiet", "--out", str(tmp_path / "r"),
                   "--motor-params", str(motor), "--encoder-params", str(encoder)])
    meta = json.loads((tmp_path / "r" / "meta.json").read_text())
    for m in table3.METRICS:
        assert rows[("regular", "pitch")][m] == pytest.approx(meta["tracking_as_logged"][m], rel=1e-12)


@pytest.mark.slow
def test_fit_recovers_a_known_friction():
    # A "hardware" Table III made by the twin itself at 1.5 mN m: the fit must pick 1.5 among its neighbours,
    # and the rows it predicts for roll must be that hardware's roll rows.
    truth = table3.ensemble_rows(1.5e-3, repeats=2)
    result = table3.fit_friction([0.5e-3, 1.5e-3, 2.5e-3], repeats=2, target=truth)
    assert result["friction_n_m"] == 1.5e-3
    misfits = [r["misfit"] for r in result["scan"]]
    assert misfits[1] == 0.0 and min(misfits[0], misfits[2]) > 0.01
    for key in (("regular", "roll"), ("irregular", "roll")):
        assert result["predicted"][key] == truth[key]


def test_bad_input_is_one_line(tmp_path, capsys):
    (tmp_path / "mine.txt").write_text("keep")
    assert run_main(fit_main, ["--out", str(tmp_path), "--repeats", "1"]) == 2
    assert run_main(fit_main, ["--out", str(tmp_path / "x"), "--friction-mnm", "-1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and "did not write" in err[0] and "non-negative" in err[1]
    assert (tmp_path / "mine.txt").read_text() == "keep" and not (tmp_path / "x").exists()


def test_the_definitions_tool_refuses_a_users_file_before_any_work(tmp_path):
    from _tools import load_tool
    from twin.errors import InputError

    mine = tmp_path / "definitions.png"
    mine.write_bytes(b"not the project's")
    with pytest.raises(InputError):
        load_tool("table3_definitions").main(["--out", str(mine)])
    assert mine.read_bytes() == b"not the project's"
