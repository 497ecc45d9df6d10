"""The ship model (section II) against independent truth: the printed formulas and eq. (5)."""

import numpy as np
import pytest

from twin.sea import ship
from twin.errors import InputError


@pytest.mark.parametrize("axis", ship.AXES)
def test_state_space_entries_match_the_printed_expressions(axis):
    # Eq. (8)/(12) as printed (though laid out garbled): each entry is a closed form in Table II's symbols.
    p = ship.load_ship(axis)
    m11 = p.ship_mass_kg + p.heave_added_mass_kg
    m22 = p.inertia_kg_m2 + p.added_inertia_kg_m2
    m35 = m53 = p.coupling_mass_kg_m
    c33, c35, c53, c55 = p.heave_stiffness_n_m, p.coupling_stiffness_n, p.coupling_stiffness_n, p.stiffness_n_m_rad
    d33, d35, d53, d55 = p.heave_damping_n_s_m, p.coupling_damping_n_s, p.coupling_damping_n_s, p.damping_n_m_s_rad
    delta = m11 * m22 - m35 * m53  # eq. (6)
    expected_a = np.array(
        [
            [0, 1, 0, 0],
            [(-m22 * c33 + m35 * c53) / delta, (-m22 * d33 + m35 * d53) / delta,
             (-m22 * c35 + m35 * c55) / delta, (-m22 * d35 + m35 * d55) / delta],
            [0, 0, 0, 1],
            [(m53 * c33 - m11 * c53) / delta, (m53 * d33 - m11 * d53) / delta,
             (m53 * c35 - m11 * c55) / delta, (m53 * d35 - m11 * d55) / delta],
        ]
    )  # fmt: skip
    expected_b = np.array([[0, 0], [m22 / delta, -m35 / delta], [0, 0], [-m53 / delta, m11 / delta]])  # eq. (9)
    a, b = ship.state_space(p)
    np.testing.assert_allclose(a, expected_a, rtol=1e-12, atol=0)
    np.testing.assert_allclose(b, expected_b, rtol=1e-12, atol=0)


def test_table_ii_values_are_loaded():
    pitch, roll = ship.load_ship("pitch"), ship.load_ship("roll")
    assert pitch.inertia_kg_m2 == 2e9 and roll.inertia_kg_m2 == 2.5e9  # Table II: I_p, I_r
    assert pitch.ship_mass_kg == roll.ship_mass_kg == 1.5e6
    assert pitch.coupling_stiffness_n == 3e6


def test_state_space_frequency_response_equals_second_order_form():
    # (jwI - A)^-1 B, rows h and theta, must equal (-w^2 M + jwD + C)^-1 of eq. (5).
    p = ship.load_ship("pitch")
    a, b = ship.state_space(p)
    for w in (0.1, 0.53, 0.9, 1.0, 3.5):
        h_ss = np.linalg.solve(1j * w * np.eye(4) - a, b)[[0, 2]]
        np.testing.assert_allclose(h_ss, ship.frequency_response(p, w), rtol=1e-10)


def test_bad_ship_file(tmp_path):
    f = tmp_path / "ship.toml"
    f.write_text("[pitch]\nship_mass_kg = 1.0\nbogus = 2\n[roll]\n")
    with pytest.raises(InputError, match="unknown key 'bogus'"):
        ship.load_ship("pitch", f)
    with pytest.raises(InputError, match="unknown axis 'yaw'"):
        ship.load_ship("yaw")
