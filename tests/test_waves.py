"""Wave spectra and excitations against their definitions."""

import dataclasses

import numpy as np
import pytest
from scipy.integrate import quad

from twin.sea import waves


@pytest.mark.parametrize("spectrum,rtol", [("pierson-moskowitz", 1e-6), ("jonswap", 0.02)])
def test_spectrum_variance_is_hs_squared_over_16(spectrum, rtol):
    # Hs = 4 sqrt(m0) defines the significant height; JONSWAP's 1 - 0.287 ln(gamma)
    # normalisation keeps it to about 1 % (DNV-RP-C205), PM exactly.
    _, irregular = waves.load_waves()
    wave = dataclasses.replace(irregular, spectrum=spectrum)
    m0, _ = quad(lambda w: waves.spectral_density_m2_s(wave, w), 0.05, 50, limit=400, points=[0.9])
    assert m0 == pytest.approx(wave.significant_height_m**2 / 16, rel=rtol)


def test_irregular_components_follow_the_paper():
    regular, irregular = waves.load_waves()
    w, af, ap = waves.irregular_amplitudes(irregular, regular)
    assert len(w) == 50 and w[0] == pytest.approx(0.1) and w[-1] == pytest.approx(3.5)  # section IV
    np.testing.assert_allclose(np.diff(w), 3.4 / 49)
    # Default sea state: the excitation's mean power equals eq. (14)'s (see waves.toml).
    assert np.sum(af**2) / 2 == pytest.approx(regular.force_amplitude_n**2 / 2, rel=0.05)
    assert w[np.argmax(ap)] == pytest.approx(0.9, abs=0.07)  # spectral peak at Tp = 2 pi / 0.9


def test_excitation_phasors_reproduce_eq_14_and_15():
    regular, irregular = waves.load_waves()
    t = np.linspace(0, 20, 101)
    ex = waves.regular_excitation(regular)
    np.testing.assert_allclose(ex.force(t), 1e7 * np.sin(1.0 * t), atol=1e-6 * 1e7)
    np.testing.assert_allclose(ex.moment(t), 5e8 * np.cos(0.9 * t), atol=1e-6 * 5e8)
    phases = waves.irregular_phases(irregular, np.random.default_rng(5))
    assert np.all((phases >= 0) & (phases < 2 * np.pi))
    w, af, ap = waves.irregular_amplitudes(irregular, regular)
    ex = waves.irregular_excitation(irregular, regular, phases)
    f = np.sum(af * np.sin(np.outer(t, w) + phases), axis=1)
    p = np.sum(ap * np.cos(np.outer(t, w) + phases), axis=1)
    np.testing.assert_allclose(ex.force(t), f, atol=1e-6 * af.sum())
    np.testing.assert_allclose(ex.moment(t), p, atol=1e-6 * ap.sum())
