"""Wave excitation of the ship model: regular (eq. 14) and irregular (eq. 15).

Both are sums of sinusoids, held here as `Excitation`: per component a
frequency and the complex phasors of the heave force F [N] and the moment P
[N m], so that F(t) = Re(sum F_k exp(j w_k t)) and likewise P(t). The
motion profile integrates the ship model exactly against these phasors.

The irregular amplitudes AF_i, AP_i, which the paper leaves open, come from a
wave spectrum (JONSWAP or Pierson-Moskowitz in its two-parameter Hs, Tp form,
which is also the ITTC/Bretschneider spectrum); see assets/params/waves.toml.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from twin.errors import InputError
from twin.params import build, default_path, path_arg, read_toml, require_positive, validate

SPECTRA = ("jonswap", "pierson-moskowitz")
WAVES = ("regular", "irregular")


@dataclass(frozen=True)
class RegularWave:
    """Eq. (14): F = A_F sin(w_F t), P = A_P cos(w_P t)."""

    force_amplitude_n: float
    force_frequency_rad_s: float
    moment_amplitude_n_m: float
    moment_frequency_rad_s: float

    def __post_init__(self) -> None:
        validate(self)  # the one set of rules (twin/params.py): numbers, finite


@dataclass(frozen=True)
class IrregularWave:
    """Eq. (15) with spectrum-derived amplitudes (see waves.toml for each choice)."""

    components: int
    min_frequency_rad_s: float
    max_frequency_rad_s: float
    spectrum: str
    reference_amplitude_m: float
    significant_height_m: float
    peak_period_s: float
    jonswap_gamma: float

    def __post_init__(self) -> None:
        validate(self)  # the one set of rules (twin/params.py), then check_irregular

    def check(self, where: str) -> None:
        check_irregular(self, where)


@dataclass(frozen=True)
class Excitation:
    """A sum of sinusoids: F(t) = Re(sum force_n[k] e^{j w_k t}), P likewise."""

    omega_rad_s: np.ndarray
    force_n: np.ndarray  # complex phasors
    moment_n_m: np.ndarray  # complex phasors

    def force(self, t_s: np.ndarray | float) -> np.ndarray:
        """F(t) [N]."""
        return _evaluate(self.omega_rad_s, self.force_n, t_s)

    def moment(self, t_s: np.ndarray | float) -> np.ndarray:
        """P(t) [N m]."""
        return _evaluate(self.omega_rad_s, self.moment_n_m, t_s)


def _evaluate(omega: np.ndarray, phasors: np.ndarray, t_s) -> np.ndarray:
    # Summed term by term, not by a matrix product, so each value depends on its own t alone
    # (a BLAS product's rounding depends on how many t there are; twin/sea/profile.py).
    t = np.asarray(t_s, dtype=float)
    out = np.zeros(t.shape, dtype=complex)
    for w, ph in zip(omega, phasors):
        out += np.exp(1j * w * t) * ph
    return np.real(out)


def load_waves(path: str | Path | None = None) -> tuple[RegularWave, IrregularWave]:
    """The [regular] and [irregular] tables of a waves TOML file."""
    path = path_arg(path, "the waves parameter file") if path is not None else default_path("waves")
    table = read_toml(path)
    for key in table:
        if key not in WAVES:
            raise InputError(f"{path}: unknown table [{key}]")
    for key in WAVES:
        if key not in table:
            raise InputError(f"{path}: missing table [{key}]")
    regular = build(RegularWave, table["regular"], f"{path} [regular]")
    irregular = build(IrregularWave, table["irregular"], f"{path} [irregular]")  # check_irregular, as it is made
    return regular, irregular


def check_irregular(wave: IrregularWave, where: str) -> None:
    if wave.spectrum not in SPECTRA:
        raise InputError(f"{where}: key 'spectrum': unknown spectrum '{wave.spectrum}', use one of {', '.join(SPECTRA)}")
    if wave.components < 1:
        raise InputError(f"{where}: key 'components': must be at least 1")
    for name in ("min_frequency_rad_s", "reference_amplitude_m", "significant_height_m", "peak_period_s"):
        require_positive(getattr(wave, name), f"{where}: key '{name}'")
    if wave.max_frequency_rad_s < wave.min_frequency_rad_s:
        raise InputError(f"{where}: key 'max_frequency_rad_s' is below 'min_frequency_rad_s'")
    if wave.jonswap_gamma < 1:
        raise InputError(f"{where}: key 'jonswap_gamma': must be at least 1")


def regular_excitation(wave: RegularWave) -> Excitation:
    """Eq. (14) as phasors: sin(w t) = Re(-j e^{j w t}), cos(w t) = Re(e^{j w t})."""
    return Excitation(
        omega_rad_s=np.array([wave.force_frequency_rad_s, wave.moment_frequency_rad_s]),
        force_n=np.array([-1j * wave.force_amplitude_n, 0.0]),
        moment_n_m=np.array([0.0, wave.moment_amplitude_n_m + 0j]),
    )


def spectral_density_m2_s(wave: IrregularWave, omega_rad_s: np.ndarray) -> np.ndarray:
    """One-sided wave elevation spectrum S(w) [m^2 s/rad] of the named kind.

    Pierson-Moskowitz in Hs, Tp form (ITTC two-parameter / Bretschneider):
    S = 5/16 Hs^2 wp^4 w^-5 exp(-5/4 (wp/w)^4). JONSWAP multiplies it by
    gamma^r, r = exp(-(w - wp)^2 / (2 sigma^2 wp^2)), sigma = 0.07 below wp and
    0.09 above, and by A = 1 - 0.287 ln(gamma) so that Hs is kept (DNV-RP-C205
    section 3.5.5).
    """
    w = np.asarray(omega_rad_s, dtype=float)
    wp = 2.0 * np.pi / wave.peak_period_s
    hs = wave.significant_height_m
    s = 5.0 / 16.0 * hs**2 * wp**4 * w**-5.0 * np.exp(-1.25 * (wp / w) ** 4)
    if wave.spectrum == "jonswap":
        sigma = np.where(w <= wp, 0.07, 0.09)
        r = np.exp(-((w - wp) ** 2) / (2.0 * sigma**2 * wp**2))
        s = s * (1.0 - 0.287 * np.log(wave.jonswap_gamma)) * wave.jonswap_gamma**r
    return s


def irregular_frequencies(wave: IrregularWave) -> np.ndarray:
    """w_i: `components` regular steps from min to max (paper: 50 in 0.1-3.5 rad/s)."""
    return np.linspace(wave.min_frequency_rad_s, wave.max_frequency_rad_s, wave.components)


def irregular_amplitudes(wave: IrregularWave, regular: RegularWave) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """w_i, AF_i [N] and AP_i [N m] of eq. (15) from the spectrum.

    a_i = sqrt(2 S(w_i) dw) is the elevation amplitude of component i; the
    excitation per metre of wave is eq. (14)'s amplitude per reference amplitude.
    """
    w = irregular_frequencies(wave)
    dw = (w[-1] - w[0]) / (len(w) - 1) if len(w) > 1 else 1.0
    a_m = np.sqrt(2.0 * spectral_density_m2_s(wave, w) * dw)
    af = regular.force_amplitude_n * a_m / wave.reference_amplitude_m
    ap = regular.moment_amplitude_n_m * a_m / wave.reference_amplitude_m
    return w, af, ap


def irregular_phases(wave: IrregularWave, rng: np.random.Generator) -> np.ndarray:
    """phi_i uniform in [0, 2 pi) from the given seeded generator (paper section IV)."""
    return rng.uniform(0.0, 2.0 * np.pi, size=wave.components)


def irregular_excitation(wave: IrregularWave, regular: RegularWave, phases_rad: np.ndarray) -> Excitation:
    """Eq. (15): F = sum AF_i sin(w_i t + phi_i), P = sum AP_i cos(w_i t + phi_i)."""
    w, af, ap = irregular_amplitudes(wave, regular)
    e = np.exp(1j * np.asarray(phases_rad))
    return Excitation(omega_rad_s=w, force_n=-1j * af * e, moment_n_m=ap * e)
