"""python -m twin.compare: alignment, metrics, report, bad input.

The "hardware" runs here are SYNTHETIC: twin runs turned into hardware-shaped
folders by twin.synthetic (a 7 ms late time base, a 50 ppm fast clock), never
presented as real logs.
"""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from twin import alignment, compare, comparison, rundata, synthetic
from twin import run as twin_run
from twin.cli import run_main

OFFSET_S, DRIFT_PPM = 0.007, 50.0  # issue 8's perturbations


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    root = tmp_path_factory.mktemp("compare")
    twin = root / "twin"
    assert twin_run.main(["--profile", "regular", "--duration", "20", "--out", str(twin), "--quiet"]) == 0
    twin2 = root / "twin_again"  # the same command again: the same seed
    assert twin_run.main(["--profile", "regular", "--duration", "20", "--out", str(twin2), "--quiet"]) == 0
    hw = synthetic.hardware_like(twin, root / "hw_synthetic", offset_s=OFFSET_S, drift_ppm=DRIFT_PPM)
    return {"root": root, "twin": twin, "twin2": twin2, "hw": hw}


def test_align_recovers_a_known_offset_and_drift_on_a_smooth_signal():
    rng = np.random.default_rng(42)
    t_b = np.arange(0, 30, 1e-3)
    f = lambda t: 0.3 * np.sin(2 * np.pi * 0.15 * t) + 0.2 * np.sin(2 * np.pi * 0.41 * t + 1.0)  # noqa: E731
    t_a = t_b.copy()
    # x_A(t) = x_B(t / (1 + drift) - offset), with encoder-like noise
    x_a = f(t_a / (1 + 80e-6) + 0.0123) + rng.normal(0, 1e-4, t_a.size)
    al = alignment.align(t_a, x_a, t_b, f(t_b))
    assert al.offset_s == pytest.approx(-0.0123, abs=2e-4)
    assert al.drift_ppm == pytest.approx(80.0, abs=10.0)
    assert np.allclose(al.to_b_clock_s(np.array([10.0])), 10.0 / (1 + al.drift_ppm * 1e-6) - al.offset_s)


def test_identical_runs_compare_to_exactly_zero(runs):
    _, _, al, result = compare.compare(runs["twin2"], runs["twin"])
    assert al.offset_s == 0.0 and al.drift_ppm == 0.0
    assert result["angle_residual_rad"]["rms"] == 0.0 and result["angle_residual_rad"]["max"] == 0.0
    for stats in result["imu_residuals"].values():
        assert stats["mean"] == 0.0 and stats["rms"] == 0.0 and stats["max"] == 0.0
    assert result["tracking"]["a"] == result["tracking"]["b"]
    assert all(v["ratio"] == 1.0 for v in result["noise_density"].values())
    assert result["verdict"]["passed"]


def test_synthetic_offset_and_drift_are_recovered(runs):
    a, b, al, result = compare.compare(runs["hw"], runs["twin"])
    assert a.meta["synthetic"] and a.source == "hardware"
    assert abs(al.offset_s - OFFSET_S) < 1e-3  # issue 8: within 1 ms
    assert abs(al.drift_ppm - DRIFT_PPM) < 10.0  # issue 8: within 10 ppm
    # Aligned, the encoder angles agree to about a count (3.8e-4 rad).
    assert result["tracking_error_source"].startswith("encoder_rad")
    assert result["angle_residual_rad"]["rms"] < 2e-4
    # The same IMU samples, moved in time and back: small residuals.
    assert max(s["rms"] for s in result["imu_residuals"].values()) < 0.05
    assert not result["verdict"]["checks"]["abs_offset_s"]["passed"]  # 7 ms is past the 5 ms tolerance


def test_cli_writes_report_metrics_and_figures(runs, capsys):
    out = runs["root"] / "cmp"
    assert run_main(compare.main, [str(runs["hw"]), str(runs["twin"]), "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "offset" in printed and "drift" in printed and "verdict" in printed
    for name in ("report.md", "metrics.json", "tracking.png", "imu.png", "spectra.png", "allan.png"):
        assert (out / name).stat().st_size > 0, name
    report = (out / "report.md").read_text()
    assert "SYNTHETIC" in report and "Table III" in report and "![tracking.png](tracking.png)" in report
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["runs"]["a"]["synthetic"] and abs(metrics["alignment"]["offset_s"] - OFFSET_S) < 1e-3
    assert set(metrics["imu_residuals"]) == set(comparison.IMU_AXES)
    assert len(metrics["spectra"]["a"]["psd"][0]) == 6 and len(metrics["allan"]["b"]["adev"][0]) == 6


def _one_line_exit_2(capsys, argv):
    code = run_main(compare.main, argv)
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and "Traceback" not in err, err
    return err


def test_bad_input_one_line_exit_2(runs, capsys, tmp_path):
    other = tmp_path / "static"
    assert twin_run.main(["--profile", "static", "--duration", "3", "--out", str(other), "--quiet", "--no-imu"]) == 0
    assert "different profiles" in _one_line_exit_2(capsys, [str(other), str(runs["twin"]), "--out", str(tmp_path / "x")])

    roll = tmp_path / "roll"
    shutil.copytree(runs["twin"], roll)
    meta = json.loads((roll / "meta.json").read_text())
    (roll / "meta.json").write_text(json.dumps({**meta, "axis": "roll"}))
    assert "different axes" in _one_line_exit_2(capsys, [str(roll), str(runs["twin"]), "--out", str(tmp_path / "x")])

    # A hardware run without its encoder column has nothing to align on.
    broken = tmp_path / "no_encoder"
    shutil.copytree(runs["hw"], broken)
    lines = (broken / "trace.csv").read_text().splitlines()
    header = lines[0].split(",")
    keep = [i for i, h in enumerate(header) if h != "encoder_rad"]
    (broken / "trace.csv").write_text("\n".join(",".join(row.split(",")[i] for i in keep) for row in lines) + "\n")
    assert "encoder_rad" in _one_line_exit_2(capsys, [str(broken), str(runs["twin"]), "--out", str(tmp_path / "x")])

    # Too short a run: no overlap to align.
    short = tmp_path / "short"
    assert twin_run.main(["--profile", "regular", "--duration", "0.5", "--out", str(short), "--quiet", "--no-imu"]) == 0
    assert "overlap" in _one_line_exit_2(capsys, [str(short), str(runs["twin"]), "--out", str(tmp_path / "x")])

    assert not (tmp_path / "x").exists()  # nothing half-written


def test_tolerances_file_is_complete_and_checked(tmp_path):
    tol = comparison.load_tolerances()
    assert all(v > 0 for v in vars(tol).values())
    bad = tmp_path / "t.toml"
    bad.write_text("[tolerances]\nmax_abs_offset_s = -1\n")
    with pytest.raises(comparison.InputError, match="missing"):
        comparison.load_tolerances(bad)


def test_rrd_side_by_side(runs, tmp_path):
    rrd = tmp_path / "pair.rrd"
    assert run_main(compare.main, [str(runs["hw"]), str(runs["twin"]), "--out", str(tmp_path / "c"), "--rrd", str(rrd)]) == 0
    assert rrd.stat().st_size > 0
    assert rundata.read_run(runs["hw"]).groundtruth is None  # the synthetic hardware has no ground truth
