"""Table III's irregular rows over the phase draws (twin/validation/table3_draws.py, tools/table3_phase_draws.py)."""

import numpy as np
import pytest
from _tools import load_tool

from twin.errors import InputError
from twin.rig import metrics
from twin.sea.profile import TABLE_STEP_S, build_profile
from twin.validation import table3, table3_draws



def _tool():
    return load_tool("table3_phase_draws")


def test_standing_counts_the_draws_below_and_within_the_tolerance():
    s = table3_draws.standing([1.0, 2.0, 2.4, 2.6, 4.0], 2.5)
    assert (s["min"], s["median"], s["max"]) == (1.0, 2.4, 4.0)
    assert s["below"] == pytest.approx(3 / 5)  # 1.0, 2.0 and 2.4
    assert s["within"] == pytest.approx(2 / 5)  # 2.4 and 2.6 are within 15 % of 2.5, 2.0 (-20 %) is not


def test_ratios_pair_the_same_draw_and_cross_ratios_every_other():
    rows = {"pitch": [{m: 1.0 for m in table3.METRICS}, {m: 2.0 for m in table3.METRICS}],
            "roll": [{m: 0.5 for m in table3.METRICS}, {m: 3.0 for m in table3.METRICS}]}
    assert [r["mae_rad"] for r in table3_draws.ratios(rows)] == [0.5, 1.5]
    assert sorted(table3_draws.cross_ratios(rows)["maxe_rad"]) == [0.25, 3.0]  # roll 0 / pitch 1, roll 1 / pitch 0


@pytest.mark.slow
def test_draw_zero_is_table3s_row_and_another_draw_runs_its_own_table():
    friction, cogging = 0.75e-3, 0.8e-3
    rows = table3_draws.draw_rows(2, 1, friction, cogging)
    shipped = table3.ensemble_rows(friction, [("irregular", a) for a in table3_draws.AXES], 1, cogging_n_m=cogging)
    for axis in table3_draws.AXES:
        assert rows[axis][0] == shipped[("irregular", axis)]  # the other path: the twin's own irregular table
        assert rows[axis][1] != rows[axis][0]
    # Draw 1's run logs against seed 1's table, the phases np.random.default_rng(1) draws (eq. 15).
    run = table3.run_repeat(("irregular", "roll", 0, friction, cogging, 1))
    prof = build_profile("irregular", "roll", None, 1)
    np.testing.assert_array_equal(run["held"], metrics.held_reference(run["time_s"], prof.time_s, prof.angle_rad, TABLE_STEP_S))
    assert prof.meta["components"]["phase_rad"] == list(np.random.default_rng(1).uniform(0.0, 2.0 * np.pi, 50))


def test_the_profiles_roll_over_pitch_is_below_one_above_the_resonances():
    # Table II: roll's inertia is the larger (2.5e9 against 2e9 kg m^2), so above both resonances (0.50 and 0.55
    # rad/s) roll answers the same wave less than pitch; eq. (14)'s regular wave (0.9 and 1.0 rad/s) shows it.
    (pm, px), (rm, rx) = (table3_draws.profile_speeds(a, 0, "regular") for a in table3_draws.AXES)
    assert 0.7 < rm / pm < 0.85 and 0.7 < rx / px < 0.85
    r = table3_draws.speed_ratios("jonswap", 0.9, 3)
    assert r.shape == (3, 2) and np.all(r < 1.0)


def test_bad_counts_are_one_line_and_the_tool_writes_nothing(tmp_path):
    with pytest.raises(InputError, match="--draws and --repeats"):
        table3_draws.check_draws(0, 5)
    out = tmp_path / "draws.png"
    with pytest.raises(InputError):
        _tool().main(["--out", str(out), "--draws", "0"])
    assert not out.exists()


def test_the_tool_refuses_a_users_file_before_any_work(tmp_path):
    mine = tmp_path / "draws.png"
    mine.write_bytes(b"not the project's")
    with pytest.raises(InputError):
        _tool().main(["--out", str(mine)])
    assert mine.read_bytes() == b"not the project's"
