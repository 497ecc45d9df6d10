"""The robustness study (twin/validation/robustness.py): its grid, its verdicts against the paper's bound, its command."""

from __future__ import annotations

import csv

import numpy as np

from twin.validation import robustness
from twin.cli import run_main
from twin.robustness import main as study_main


def test_grid_takes_every_combination_and_a_zero_cogging_once():
    g = robustness.grid([0.0, 1e-3], [0.0, 2e-3], [0.0, np.pi / 2], [0.0, 5e-4])
    # friction 2 x (cogging 0 once + cogging 2 mN m at two phases) x noise 2
    assert len(g) == 2 * 3 * 2 == len(set(g))
    assert all(d.cogging_phase_rad == 0.0 for d in g if d.cogging_n_m == 0.0)
    assert len(robustness.paper_cases(range(10))) == 2 + 2 * 10


def test_the_ideal_plant_holds_the_paper_bound_and_strong_friction_stops_the_rig():
    case = robustness.Case("pitch", "regular")
    ideal = robustness.track(case, robustness.Disturbance())
    assert robustness.holds(ideal) and ideal["slip_s"] == 0.0  # the paper's bound: MAXE < 0.012 rad
    # 30 mN m of dry friction against a loop that holds 1.8 N m/rad at 1 mrad (Kp g K / R) and resets
    # its integral every 10 ms step: the steps wait, the schedule falls behind.
    stuck = robustness.track(case, robustness.Disturbance(friction_n_m=0.03))
    assert not robustness.holds(stuck) and stuck["slip_s"] > 0.1


def test_the_command_writes_its_table_and_refuses_a_foreign_folder(tmp_path, capsys):
    out = tmp_path / "study"
    args = ["--out", str(out), "--seeds", "0", "--friction-mnm", "0", "--cogging-mnm", "0", "--noise-mrad", "0", "--workers", "1"]
    assert run_main(study_main, args) == 0
    with open(out / "results.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert [(r["axis"], r["wave"]) for r in rows] == [("pitch", "regular"), ("roll", "regular")]
    assert "2 of 2 runs hold" in (out / "README.md").read_text()
    assert (out / "robustness.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert run_main(study_main, args) == 0  # its own outputs are replaced
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "notes.txt").write_text("keep")
    capsys.readouterr()
    assert run_main(study_main, ["--out", str(tmp_path / "mine"), "--quick"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "holds other files" in err[0]
    assert (tmp_path / "mine" / "notes.txt").read_text() == "keep"
    assert run_main(study_main, ["--out", str(tmp_path / "x"), "--noise-mrad", "-1"]) == 2
