"""MAX21100 IMU model: true MuJoCo readings in, register counts and SI samples out.

The chain, per sensor (gyroscope and accelerometer), follows the chip:

1. **On-chip low-pass** at the input (loop) rate, before sampling, so that the
   10 ms staircase's 100 Hz vibration and its harmonics are attenuated or
   aliased as the chip would give them. The filter is a 2nd-order Butterworth
   at the configured -3 dB bandwidth, discretised by the bilinear transform
   with pre-warping (the -3 dB point is exact). Why this form (an
   assumption: the chip's digital filter is not documented, only one
   bandwidth figure per setting): a Butterworth is flat in the pass band and
   does not peak, so the setting is its -3 dB point and nothing else; the
   2nd order falls at 40 dB/decade, so the wide settings still attenuate the
   staircase's harmonics at and above the ODR (which alias) where a single
   pole would pass most of them. A hardware sweep can replace it. The filter
   starts in steady state on the first input, as on a chip that was running
   before the log. Its coefficients are closed-form and it runs compiled
   (twin/sensor/iir.py): scipy.signal's bits, without scipy.signal's import.
2. **Sampling** on the sensor's own clock: sample k is taken at loop time
   ``t_k = clock_offset_s + k / (odr_hz * (1 + clock_drift_ppm * 1e-6))`` for
   every integer k (positive drift: the sensor runs fast), the first sample
   being the first grid point at or after the first input time. The filtered
   input is interpolated linearly between loop samples.
3. **Deterministic errors**, drawn once at construction from the generator:
   ``w = (I + diag(s_g)) (I + M_g) w_S + G f_S`` and
   ``f = (I + diag(s_a)) (I + M_a) f_S``, with per-axis scale-factor errors s,
   small-angle misalignment M (off-diagonal terms; row i from axis i's sigma)
   and the gyro's g-sensitivity matrix G (row i from axis i's sigma). A
   parameter file may fix any of them instead (gyro_turn_on_bias_rad_s,
   *_scale_factor_pct, *_misalignment_rad, ...: a static-pose calibration's
   fit, twin/sensor/imu_calibration.py); they are still drawn, then replaced.
4. **Bias** ``b = turn-on + Gauss-Markov + random walk``, the last two stepped
   once per sample at the sensor's period 1/odr_hz (exact discretisation).
5. **White noise** added after the filter, at the output rate, with sigma
   ``N * sqrt(odr_hz)`` per sample: the Allan deviation of the output then
   reads exactly the configured density N at tau = 1 s (kalibr / IEEE 952
   convention, ``sigma_d = N / sqrt(dt)``). Adding it before the filter would
   make the output density depend on the bandwidth and, for bandwidths near
   the Nyquist rate, alias noise back into the band, so the configured figure
   would not be the one measured. The cost: the model's noise stays white up
   to odr_hz / 2 whatever the bandwidth (pessimistic above a narrow bandwidth).
   A datasheet's one-sided density N1 corresponds to N = N1 / sqrt(2).
6. **Quantisation and saturation**: counts = round(x / scale), clipped to int16
   (the register's limits, with the analog front end assumed to have headroom
   beyond full scale); the SI outputs are exactly counts * scale.

Every random draw comes from the ``np.random.Generator`` given to the model
(docs/design.md): the constant errors in a fixed order at construction, the
per-sample noise from 18 child generators split off it (``Generator.spawn``),
one per noise channel. So the output does not depend on how the input is cut
into chunks: a 1-hour run can be streamed chunk by chunk with the same bytes
as one call, and the same seed gives the same bytes.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np

from twin.sensor import iir
from twin.errors import InputError
from twin.params import build, default_path, read_toml

# Allowed settings, from the open drivers named in assets/params/imu.toml.
GYRO_RANGES_DPS = (250, 500, 1000, 2000)
ACCEL_RANGES_G = (2, 4, 8, 16)
FULL_SCALE_COUNTS = (32768, 30000)
# The accelerometer's ODR steps (2 kHz / 2^n); the gyro's go higher, but both
# sensors are sampled at one ODR here.
ODRS_HZ = (2000.0, 1000.0, 500.0, 250.0, 125.0, 62.5, 31.25)
GYRO_BANDWIDTHS_HZ = (2.0, 4.0, 6.0, 8.0, 10.0, 14.0, 22.0, 32.0, 50.0, 75.0,
                      100.0, 150.0, 200.0, 250.0, 300.0, 400.0)
# The accelerometer's bandwidth is odr_hz divided by one of these.
ACCEL_BANDWIDTH_DIVISORS = (48, 22, 9, 3)
ACCEL_BANDWIDTH_TOLERANCE = 0.01  # relative: lets a TOML file write 20.83 for 1000/48

# The 'g' of the accelerometer's range (CGPM standard gravity).
STANDARD_GRAVITY_M_S2 = 9.80665
INT16_MIN = -32768
INT16_MAX = 32767

# 2nd-order Butterworth, see the module docstring.
LOWPASS_ORDER = 2

EUROC_IMU_HEADER = (
    "#timestamp [ns],w_RS_S_x [rad s^-1],w_RS_S_y [rad s^-1],w_RS_S_z [rad s^-1],"
    "a_RS_S_x [m s^-2],a_RS_S_y [m s^-2],a_RS_S_z [m s^-2]"
)
RAW_HEADER = (
    "#timestamp [ns],gyro_x [count],gyro_y [count],gyro_z [count],"
    "accel_x [count],accel_y [count],accel_z [count]"
)

_PER_AXIS_NONNEGATIVE = (
    "gyro_noise_density_rad_s_rthz", "gyro_bias_sigma_rad_s", "gyro_random_walk_rad_s2_rthz",
    "gyro_turn_on_bias_sigma_rad_s", "gyro_scale_factor_sigma_pct", "gyro_misalignment_sigma_rad",
    "gyro_g_sensitivity_sigma_rad_s_per_m_s2",
    "accel_noise_density_m_s2_rthz", "accel_bias_sigma_m_s2", "accel_random_walk_m_s3_rthz",
    "accel_turn_on_bias_sigma_m_s2", "accel_scale_factor_sigma_pct", "accel_misalignment_sigma_rad",
)
_PER_AXIS_POSITIVE = ("gyro_bias_correlation_time_s", "accel_bias_correlation_time_s")
# Optional fixed constant errors (a calibration's fit, python -m twin.calibrate
# --static-poses) and how many numbers each takes. Absent (None): drawn per seed.
FIXED_ERROR_LENGTHS = {
    "gyro_turn_on_bias_rad_s": 3, "accel_turn_on_bias_m_s2": 3,
    "gyro_scale_factor_pct": 3, "accel_scale_factor_pct": 3,
    "gyro_misalignment_rad": 6, "accel_misalignment_rad": 6,
    "gyro_g_sensitivity_rad_s_per_m_s2_rows": 9,
}
# The (row, column) of the misalignment matrix M that each of the six numbers
# of *_misalignment_rad fills: xy, xz, yx, yz, zx, zy. Row i, column j: how
# much of the input along axis j the axis i reads (rad).
MISALIGNMENT_ENTRIES = ((0, 1), (0, 2), (1, 0), (1, 2), (2, 0), (2, 1))


@dataclasses.dataclass(frozen=True)
class ImuParams:
    """MAX21100 settings and error model (assets/params/imu.toml, table ``[imu]``).

    Every per-axis term is a tuple (x, y, z) in the sensor frame S. The origin
    of each default is in the TOML file.

    Parameters
    ----------
    gyro_range_dps : int
        Gyro full scale, +-250/500/1000/2000 deg/s.
    accel_range_g : int
        Accelerometer full scale, +-2/4/8/16 g (g = 9.80665 m/s^2).
    full_scale_counts : int
        Counts that stand for +-full scale: 32768 or 30000 (the drivers disagree).
    odr_hz : float
        Output data rate of both sensors on the sensor's clock.
    gyro_bandwidth_hz : float
        Gyro low-pass -3 dB frequency, one of GYRO_BANDWIDTHS_HZ.
    accel_bandwidth_hz : float
        Accelerometer low-pass -3 dB frequency, odr_hz / (48, 22, 9 or 3).
    lowpass_enabled : bool
        False bypasses both low-pass filters (ideal mode).
    quantization_enabled : bool
        False leaves the SI outputs unrounded (ideal mode); the counts are
        still the nearest integers and saturation still applies.
    clock_drift_ppm : float
        Rate error of the sensor's clock against the loop's, positive = fast.
    clock_offset_s : float
        Loop time of the sensor's sample number 0 (the phase of its grid).
    gyro_noise_density_rad_s_rthz : tuple of 3 floats
        White rate noise N (Allan deviation at tau = 1 s).
    gyro_bias_sigma_rad_s : tuple of 3 floats
        Steady-state sigma of the Gauss-Markov bias instability.
    gyro_bias_correlation_time_s : tuple of 3 floats
        Its correlation time (> 0).
    gyro_random_walk_rad_s2_rthz : tuple of 3 floats
        Rate random walk K (Allan deviation K sqrt(tau / 3)).
    gyro_turn_on_bias_sigma_rad_s : tuple of 3 floats
        Sigma of the constant bias drawn at construction.
    gyro_scale_factor_sigma_pct : tuple of 3 floats
        Sigma of the scale-factor error drawn at construction, percent.
    gyro_misalignment_sigma_rad : tuple of 3 floats
        Sigma of each of the two small misalignment angles of each axis.
    gyro_g_sensitivity_sigma_rad_s_per_m_s2 : tuple of 3 floats
        Sigma of each entry of the g-sensitivity matrix's row for that axis.
    accel_noise_density_m_s2_rthz : tuple of 3 floats
        White acceleration noise N.
    accel_bias_sigma_m_s2 : tuple of 3 floats
        Steady-state sigma of the Gauss-Markov bias instability.
    accel_bias_correlation_time_s : tuple of 3 floats
        Its correlation time (> 0).
    accel_random_walk_m_s3_rthz : tuple of 3 floats
        Acceleration random walk K.
    accel_turn_on_bias_sigma_m_s2 : tuple of 3 floats
        Sigma of the constant bias drawn at construction.
    accel_scale_factor_sigma_pct : tuple of 3 floats
        Sigma of the scale-factor error, percent.
    accel_misalignment_sigma_rad : tuple of 3 floats
        Sigma of each of the two small misalignment angles of each axis.
    gyro_turn_on_bias_rad_s, accel_turn_on_bias_m_s2 : tuple of 3 floats or None
        Fixed turn-on biases replacing the draws (None: drawn from the sigma).
    gyro_scale_factor_pct, accel_scale_factor_pct : tuple of 3 floats or None
        Fixed scale-factor errors s, percent (the matrix's 1 + s / 100).
    gyro_misalignment_rad, accel_misalignment_rad : tuple of 6 floats or None
        Fixed off-diagonal misalignment M, entries in MISALIGNMENT_ENTRIES
        order (xy, xz, yx, yz, zx, zy).
    gyro_g_sensitivity_rad_s_per_m_s2_rows : tuple of 9 floats or None
        Fixed g-sensitivity matrix G, row-major (row = gyro axis).

    The fixed values take the place of the drawn ones after the draws, so the
    generator's sequence (and every per-sample draw) is the same with or
    without them.
    """

    gyro_range_dps: int
    accel_range_g: int
    full_scale_counts: int
    odr_hz: float
    gyro_bandwidth_hz: float
    accel_bandwidth_hz: float
    lowpass_enabled: bool
    quantization_enabled: bool
    clock_drift_ppm: float
    clock_offset_s: float
    gyro_noise_density_rad_s_rthz: tuple[float, float, float]
    gyro_bias_sigma_rad_s: tuple[float, float, float]
    gyro_bias_correlation_time_s: tuple[float, float, float]
    gyro_random_walk_rad_s2_rthz: tuple[float, float, float]
    gyro_turn_on_bias_sigma_rad_s: tuple[float, float, float]
    gyro_scale_factor_sigma_pct: tuple[float, float, float]
    gyro_misalignment_sigma_rad: tuple[float, float, float]
    gyro_g_sensitivity_sigma_rad_s_per_m_s2: tuple[float, float, float]
    accel_noise_density_m_s2_rthz: tuple[float, float, float]
    accel_bias_sigma_m_s2: tuple[float, float, float]
    accel_bias_correlation_time_s: tuple[float, float, float]
    accel_random_walk_m_s3_rthz: tuple[float, float, float]
    accel_turn_on_bias_sigma_m_s2: tuple[float, float, float]
    accel_scale_factor_sigma_pct: tuple[float, float, float]
    accel_misalignment_sigma_rad: tuple[float, float, float]
    gyro_turn_on_bias_rad_s: tuple[float, float, float] | None = None
    accel_turn_on_bias_m_s2: tuple[float, float, float] | None = None
    gyro_scale_factor_pct: tuple[float, float, float] | None = None
    accel_scale_factor_pct: tuple[float, float, float] | None = None
    gyro_misalignment_rad: tuple[float, ...] | None = None
    accel_misalignment_rad: tuple[float, ...] | None = None
    gyro_g_sensitivity_rad_s_per_m_s2_rows: tuple[float, ...] | None = None


def load_imu(path: str | Path | None = None) -> ImuParams:
    """Load and check the IMU parameters.

    Parameters
    ----------
    path : str or Path, optional
        TOML file with an ``[imu]`` table; default assets/params/imu.toml.

    Returns
    -------
    ImuParams
        The checked parameters.

    Raises
    ------
    InputError
        Missing file, unknown or missing key, an unsupported setting or a
        negative error term; the message names the file and the key.
    """
    path = Path(path) if path is not None else default_path("imu")
    where = f"{path} [imu]"
    table = read_toml(path).get("imu")
    if table is None:
        raise InputError(f"{path}: no [imu] table")
    params = build(ImuParams, table, where)
    check_imu(params, where)
    return params


def check_imu(params: ImuParams, where: str = "ImuParams") -> None:
    """Refuse unsupported settings and negative error terms.

    Parameters
    ----------
    params : ImuParams
        The parameters to check.
    where : str
        What to name in the message (file and table).

    Raises
    ------
    InputError
        The first offending key, named in the message.
    """
    p = params

    def refuse(key: str, why: str) -> None:
        raise InputError(f"{where}: key '{key}' {why}, got {getattr(p, key)!r}")

    if p.gyro_range_dps not in GYRO_RANGES_DPS:
        refuse("gyro_range_dps", f"must be one of {', '.join(map(str, GYRO_RANGES_DPS))} (MAX21100 ranges)")
    if p.accel_range_g not in ACCEL_RANGES_G:
        refuse("accel_range_g", f"must be one of {', '.join(map(str, ACCEL_RANGES_G))} (MAX21100 ranges)")
    if p.full_scale_counts not in FULL_SCALE_COUNTS:
        refuse("full_scale_counts", "must be 32768 or 30000")
    if p.odr_hz not in ODRS_HZ:
        refuse("odr_hz", f"must be one of {', '.join(f'{f:g}' for f in ODRS_HZ)} Hz (MAX21100 steps)")
    if p.gyro_bandwidth_hz not in GYRO_BANDWIDTHS_HZ:
        refuse("gyro_bandwidth_hz", f"must be one of {', '.join(f'{f:g}' for f in GYRO_BANDWIDTHS_HZ)} Hz (MAX21100 steps)")
    if accel_bandwidth_divisor(p) is None:
        steps = ", ".join(f"{p.odr_hz / d:.4g}" for d in ACCEL_BANDWIDTH_DIVISORS)
        refuse("accel_bandwidth_hz", f"must be odr_hz / 48, 22, 9 or 3 (MAX21100 steps: {steps} Hz at odr_hz = {p.odr_hz:g})")
    if abs(p.clock_drift_ppm) >= 1e5:
        refuse("clock_drift_ppm", "must lie within +-1e5 ppm")
    for key in _PER_AXIS_NONNEGATIVE + _PER_AXIS_POSITIVE:
        value = getattr(p, key)
        if not isinstance(value, tuple) or len(value) != 3:
            refuse(key, "must have 3 numbers (x, y, z)")
        if key in _PER_AXIS_POSITIVE and not all(v > 0 for v in value):
            refuse(key, "must be positive")
        if any(v < 0 for v in value):
            refuse(key, "must not be negative")
    for key, n in FIXED_ERROR_LENGTHS.items():
        value = getattr(p, key)
        if value is None:
            continue
        if not isinstance(value, tuple) or len(value) != n or not all(math.isfinite(v) for v in value):
            refuse(key, f"must have {n} finite numbers")
        if key.endswith("_scale_factor_pct") and not all(v > -100.0 for v in value):
            refuse(key, "must be above -100 % (a sensor that still reads its axis)")


def accel_bandwidth_divisor(params: ImuParams) -> int | None:
    """The ODR divisor that accel_bandwidth_hz stands for, or None if none fits."""
    for d in ACCEL_BANDWIDTH_DIVISORS:
        if abs(params.accel_bandwidth_hz * d / params.odr_hz - 1.0) <= ACCEL_BANDWIDTH_TOLERANCE:
            return d
    return None


def ideal(params: ImuParams) -> ImuParams:
    """The same sensor with every error, noise, filter and clock error off.

    Range, full-scale counts and ODR are kept, so the output is the exact input
    sampled at the ODR (linear interpolation between loop samples), clipped only
    at full scale. For ``--ideal-imu``.

    Parameters
    ----------
    params : ImuParams
        The sensor to idealise (not modified).

    Returns
    -------
    ImuParams
        A new parameter set.
    """
    zeros = (0.0, 0.0, 0.0)
    return dataclasses.replace(
        params,
        lowpass_enabled=False,
        quantization_enabled=False,
        clock_drift_ppm=0.0,
        clock_offset_s=0.0,
        **{key: zeros for key in _PER_AXIS_NONNEGATIVE},
        **{key: None for key in FIXED_ERROR_LENGTHS},
    )


# ---- scale: counts <-> SI -------------------------------------------------------

def gyro_scale_rad_s(params: ImuParams) -> float:
    """Gyro sensitivity: rad/s per count (full scale / full_scale_counts)."""
    return math.radians(params.gyro_range_dps) / params.full_scale_counts


def accel_scale_m_s2(params: ImuParams) -> float:
    """Accelerometer sensitivity: m/s^2 per count (full scale / full_scale_counts)."""
    return params.accel_range_g * STANDARD_GRAVITY_M_S2 / params.full_scale_counts


def _scales(params: ImuParams) -> np.ndarray:
    return np.array([gyro_scale_rad_s(params)] * 3 + [accel_scale_m_s2(params)] * 3)


def counts_to_si(raw: np.ndarray, params: ImuParams) -> np.ndarray:
    """Register counts to SI units, exactly counts * scale.

    Parameters
    ----------
    raw : array (M, 6) of integers
        Gyro x, y, z then accelerometer x, y, z counts.
    params : ImuParams
        Range and full-scale counts.

    Returns
    -------
    array (M, 6) of float64
        Gyro rad/s then accelerometer m/s^2.
    """
    raw = np.asarray(raw)
    if raw.ndim != 2 or raw.shape[1] != 6:
        raise ValueError(f"raw must be M x 6, got shape {raw.shape}")
    return raw.astype(np.float64) * _scales(params)


def si_to_counts(si: np.ndarray, params: ImuParams) -> np.ndarray:
    """SI values to register counts: nearest count, clipped to int16.

    Parameters
    ----------
    si : array (M, 6)
        Gyro rad/s then accelerometer m/s^2.
    params : ImuParams
        Range and full-scale counts.

    Returns
    -------
    array (M, 6) of int16
        ``si_to_counts(counts_to_si(raw)) == raw`` for every int16 raw.
    """
    counts, _ = _quantise(np.asarray(si, dtype=np.float64), _scales(params))
    return counts


def _quantise(x: np.ndarray, scale: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    # Round half to even (np.rint), as a digital filter's output rounding would.
    c = np.rint(x / scale)
    saturated = (c > INT16_MAX) | (c < INT16_MIN)
    np.minimum(c, INT16_MAX, out=c)  # np.clip is several times slower
    np.maximum(c, INT16_MIN, out=c)
    return c.astype(np.int16), saturated


# ---- on-chip low-pass -------------------------------------------------------------

def lowpass_sos(cutoff_hz: float, rate_hz: float) -> np.ndarray:
    """Second-order sections of the on-chip low-pass at the input rate.

    Parameters
    ----------
    cutoff_hz : float
        -3 dB frequency, below rate_hz / 2.
    rate_hz : float
        Rate of the samples it filters.

    Returns
    -------
    array (1, 6)
        A 2nd-order Butterworth by the bilinear transform with pre-warping.
    """
    if not 0 < cutoff_hz < rate_hz / 2:
        raise ValueError(f"low-pass cutoff {cutoff_hz} Hz must lie in (0, {rate_hz / 2}) Hz for input at {rate_hz} Hz")
    # H(s) = 1 / (s^2 + sqrt(2) s + 1) with s = (1 - 1/z) / (k (1 + 1/z)), k = tan(pi fc / fs):
    # the bilinear transform pre-warped so that the -3 dB point lands on fc.
    k = math.tan(math.pi * cutoff_hz / rate_hz)
    norm = 1.0 / (1.0 + math.sqrt(2.0) * k + k * k)
    b0 = k * k * norm
    return np.array([[b0, 2.0 * b0, b0, 1.0, 2.0 * (k * k - 1.0) * norm, (1.0 - math.sqrt(2.0) * k + k * k) * norm]])


def lowpass_response(f_hz: np.ndarray | float, cutoff_hz: float, rate_hz: float) -> np.ndarray:
    """Complex frequency response of the on-chip low-pass, evaluated analytically.

    Parameters
    ----------
    f_hz : float or array
        Frequencies, below rate_hz / 2.
    cutoff_hz, rate_hz : float
        As for lowpass_sos.

    Returns
    -------
    complex array
        H(exp(j 2 pi f / rate)); its magnitude is
        ``1 / sqrt(1 + (tan(pi f / rate) / tan(pi cutoff / rate))**4)``.
    """
    sos = lowpass_sos(cutoff_hz, rate_hz)
    z = np.exp(1j * 2 * np.pi * np.asarray(f_hz, dtype=float) / rate_hz)
    h = np.ones_like(z)
    for b0, b1, b2, a0, a1, a2 in sos:
        h = h * (b0 + b1 / z + b2 / z**2) / (a0 + a1 / z + a2 / z**2)
    return h


class _LowPass:
    """The low-pass on three axes, its state carried from chunk to chunk."""

    def __init__(self, cutoff_hz: float, rate_hz: float):
        self.sos = lowpass_sos(cutoff_hz, rate_hz)
        self.zi = None

    def __call__(self, x: np.ndarray) -> np.ndarray:
        if self.zi is None:  # steady state on the first input: no start-up transient
            self.zi = iir.steady_state(self.sos)[None, :, :] * x[0][:, None, None]
        y, self.zi = iir.sosfilt(self.sos, x, self.zi)
        return y


# ---- the model --------------------------------------------------------------------

@dataclasses.dataclass(frozen=True)
class ImuSamples:
    """The samples one call of Max21100.process gives (M samples).

    Attributes
    ----------
    time_s : array (M,)
        Sample times on the sensor's clock, expressed in the loop's time base.
    gyro_rad_s : array (M, 3)
        Angular rate in S after every error, quantisation and saturation.
    accel_m_s2 : array (M, 3)
        Specific force in S, likewise.
    raw : array (M, 6) of int16
        Register counts, gyro x, y, z then accelerometer x, y, z.
    gyro_bias_rad_s : array (M, 3)
        True total gyro bias (turn-on + instability + random walk), for ground truth.
    accel_bias_m_s2 : array (M, 3)
        True total accelerometer bias, likewise.
    saturated : array (M, 6) of bool
        Where the count was clipped at the int16 limits.
    """

    time_s: np.ndarray
    gyro_rad_s: np.ndarray
    accel_m_s2: np.ndarray
    raw: np.ndarray
    gyro_bias_rad_s: np.ndarray
    accel_bias_m_s2: np.ndarray
    saturated: np.ndarray

    def __len__(self) -> int:
        return len(self.time_s)

    def timestamps_ns(self) -> np.ndarray:
        """EuRoC timestamps: int64 nanoseconds, rounded to the nearest."""
        return np.rint(self.time_s * 1e9).astype(np.int64)

    @staticmethod
    def concatenate(chunks: list[ImuSamples]) -> ImuSamples:
        """One ImuSamples from consecutive chunks (at least one)."""
        if not chunks:
            raise ValueError("no chunks to concatenate")
        return ImuSamples(**{f.name: np.concatenate([getattr(c, f.name) for c in chunks])
                             for f in dataclasses.fields(ImuSamples)})


def _mat3(a: np.ndarray, x: np.ndarray) -> np.ndarray:
    """a (3, 3) times the columns of x (3, M), written out so that every sample's
    result is bit-identical whatever M (a BLAS call may not be)."""
    return np.stack([a[i, 0] * x[0] + a[i, 1] * x[1] + a[i, 2] * x[2] for i in range(3)])


def misalignment_matrix(entries) -> np.ndarray:
    """The 3 x 3 misalignment M (zero diagonal) from its six off-diagonal numbers (MISALIGNMENT_ENTRIES order)."""
    m = np.zeros((3, 3))
    for (i, j), v in zip(MISALIGNMENT_ENTRIES, entries, strict=True):
        m[i, j] = v
    return m


class Max21100:
    """A MAX21100 fed with true readings at the loop rate, chunk by chunk.

    Parameters
    ----------
    params : ImuParams
        Settings and error model (checked here).
    rng : np.random.Generator
        Source of every random draw: the constant errors at construction, then
        per sample the white noise and the bias processes.
    input_rate_hz : float
        Rate of the true readings given to process (the loop rate, 10 kHz in
        the twin); it must exceed twice each enabled low-pass bandwidth.

    Attributes
    ----------
    gyro_turn_on_bias_rad_s, accel_turn_on_bias_m_s2 : array (3,)
        The constant biases (drawn, or the parameters' fixed values).
    gyro_matrix, accel_matrix : array (3, 3)
        (I + diag(scale error)) (I + misalignment), drawn or fixed.
    gyro_g_sensitivity_rad_s_per_m_s2 : array (3, 3)
        The drawn g-sensitivity matrix.
    sample_rate_hz : float
        The sensor's sample rate in the loop's time base, odr_hz (1 + drift).
    sample_period_s : float
        Its inverse.
    """

    def __init__(self, params: ImuParams, rng: np.random.Generator, input_rate_hz: float = 10000.0):
        check_imu(params)
        if not isinstance(rng, np.random.Generator):
            raise TypeError("rng must be a numpy.random.Generator (explicit random state, docs/design.md)")
        if not input_rate_hz > 0:
            raise ValueError(f"input_rate_hz must be positive, got {input_rate_hz!r}")
        p = params
        self.params = p
        self.input_rate_hz = float(input_rate_hz)
        self._rng = rng
        self._scale = _scales(p)
        # Sample times as k / rate (not k * period): a correctly rounded division
        # makes a phase-locked grid land exactly on loop times i / input_rate_hz.
        self.sample_rate_hz = p.odr_hz * (1.0 + p.clock_drift_ppm * 1e-6)
        self.sample_period_s = 1.0 / self.sample_rate_hz

        # Constant errors, drawn once in this fixed order.
        def draw(sigma) -> np.ndarray:
            return np.asarray(sigma) * rng.standard_normal(3)

        def off_diagonal(sigma) -> np.ndarray:
            m = np.asarray(sigma)[:, None] * rng.standard_normal((3, 3))
            np.fill_diagonal(m, 0.0)
            return m

        self.gyro_turn_on_bias_rad_s = draw(p.gyro_turn_on_bias_sigma_rad_s)
        self.accel_turn_on_bias_m_s2 = draw(p.accel_turn_on_bias_sigma_m_s2)
        gyro_sf = draw(p.gyro_scale_factor_sigma_pct) / 100.0
        accel_sf = draw(p.accel_scale_factor_sigma_pct) / 100.0
        gyro_mis = off_diagonal(p.gyro_misalignment_sigma_rad)
        accel_mis = off_diagonal(p.accel_misalignment_sigma_rad)
        self.gyro_g_sensitivity_rad_s_per_m_s2 = (
            np.asarray(p.gyro_g_sensitivity_sigma_rad_s_per_m_s2)[:, None] * rng.standard_normal((3, 3)))
        # Fixed values (a calibration's fit) replace the draws only now: drawn
        # anyway, the generator's sequence and every later draw stay the same.
        if p.gyro_turn_on_bias_rad_s is not None:
            self.gyro_turn_on_bias_rad_s = np.array(p.gyro_turn_on_bias_rad_s)
        if p.accel_turn_on_bias_m_s2 is not None:
            self.accel_turn_on_bias_m_s2 = np.array(p.accel_turn_on_bias_m_s2)
        if p.gyro_scale_factor_pct is not None:
            gyro_sf = np.array(p.gyro_scale_factor_pct) / 100.0
        if p.accel_scale_factor_pct is not None:
            accel_sf = np.array(p.accel_scale_factor_pct) / 100.0
        if p.gyro_misalignment_rad is not None:
            gyro_mis = misalignment_matrix(p.gyro_misalignment_rad)
        if p.accel_misalignment_rad is not None:
            accel_mis = misalignment_matrix(p.accel_misalignment_rad)
        if p.gyro_g_sensitivity_rad_s_per_m_s2_rows is not None:
            self.gyro_g_sensitivity_rad_s_per_m_s2 = np.array(p.gyro_g_sensitivity_rad_s_per_m_s2_rows).reshape(3, 3)
        self.gyro_matrix = (1.0 + gyro_sf)[:, None] * (np.eye(3) + gyro_mis)
        self.accel_matrix = (1.0 + accel_sf)[:, None] * (np.eye(3) + accel_mis)

        # Bias processes and white noise on the sensor's period (its own clock).
        dt = 1.0 / p.odr_hz
        corr = np.array(p.gyro_bias_correlation_time_s + p.accel_bias_correlation_time_s)
        gm_sigma = np.array(p.gyro_bias_sigma_rad_s + p.accel_bias_sigma_m_s2)
        self._gm_phi = np.exp(-dt / corr)
        self._gm_step = gm_sigma * np.sqrt(-np.expm1(-2.0 * dt / corr))  # keeps the variance at sigma^2
        self._rw_step = np.array(p.gyro_random_walk_rad_s2_rthz + p.accel_random_walk_m_s3_rthz) * math.sqrt(dt)
        self._white = np.array(p.gyro_noise_density_rad_s_rthz + p.accel_noise_density_m_s2_rthz) * math.sqrt(p.odr_hz)
        # Per-sample noise streams, split off the given generator (white x6,
        # Gauss-Markov x6, random walk x6 in that order).
        self._streams = rng.spawn(18)
        self._stochastic = bool(np.any(gm_sigma > 0) or np.any(self._rw_step > 0) or np.any(self._white > 0))
        self._gm_state = gm_sigma * rng.standard_normal(6)  # stationary from the start
        self._rw_state = np.zeros(6)
        self._turn_on = np.concatenate([self.gyro_turn_on_bias_rad_s, self.accel_turn_on_bias_m_s2])

        self._gyro_lp = _LowPass(p.gyro_bandwidth_hz, self.input_rate_hz) if p.lowpass_enabled else None
        self._accel_lp = _LowPass(p.accel_bandwidth_hz, self.input_rate_hz) if p.lowpass_enabled else None
        self._last = None  # (time, filtered gyro, filtered accel) of the previous chunk's last input
        self._next_k = None  # index on the sensor's grid of the next sample to emit

    def _draw(self, first: int, m: int, sigma: np.ndarray) -> np.ndarray:
        """(6, m) normal draws times sigma, from streams first..first+5."""
        z = np.zeros((6, m))
        for i in range(6):
            if sigma[i] > 0:
                z[i] = self._streams[first + i].standard_normal(m)
                z[i] *= sigma[i]
        return z

    def drawn_errors(self) -> dict:
        """The constant errors drawn at construction, as plain lists (for meta.json)."""
        return {
            "gyro_turn_on_bias_rad_s": self.gyro_turn_on_bias_rad_s.tolist(),
            "accel_turn_on_bias_m_s2": self.accel_turn_on_bias_m_s2.tolist(),
            "gyro_matrix": self.gyro_matrix.tolist(),
            "accel_matrix": self.accel_matrix.tolist(),
            "gyro_g_sensitivity_rad_s_per_m_s2": self.gyro_g_sensitivity_rad_s_per_m_s2.tolist(),
        }

    def _grid_time(self, k) -> float:
        return self.params.clock_offset_s + k / self.sample_rate_hz

    def _check_input(self, t_s, gyro_rad_s, accel_m_s2):
        t = np.asarray(t_s, dtype=np.float64)
        w = np.asarray(gyro_rad_s, dtype=np.float64)
        f = np.asarray(accel_m_s2, dtype=np.float64)
        n = t.shape[0] if t.ndim == 1 else -1
        if n < 1 or w.shape != (n, 3) or f.shape != (n, 3):
            raise ValueError(f"expected t_s (N,), gyro and accel (N, 3); got {t.shape}, {w.shape}, {f.shape}")
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(w)) and np.all(np.isfinite(f))):
            raise ValueError("input has non-finite values")
        dt = 1.0 / self.input_rate_hz
        steps = np.diff(t) if self._last is None else np.diff(np.concatenate(([self._last[0]], t)))
        # The filter assumes evenly spaced input at input_rate_hz, chunks back to back.
        if steps.size and np.max(np.abs(steps - dt)) > 1e-6 * dt:
            raise ValueError(f"input times must be consecutive and evenly spaced at 1/{self.input_rate_hz:g} s "
                             f"(worst step {steps[np.argmax(np.abs(steps - dt))]!r} s)")
        return t, w, f

    def process(self, t_s: np.ndarray, gyro_rad_s: np.ndarray, accel_m_s2: np.ndarray) -> ImuSamples:
        """Feed the next chunk of true readings; get the sensor samples that fall in it.

        Parameters
        ----------
        t_s : array (N,)
            Loop times of the readings, evenly spaced at 1 / input_rate_hz and
            continuing the previous chunk. Best computed as
            ``step_index / input_rate_hz`` (not summed step by step): a
            phase-locked sensor grid then lands exactly on loop samples.
        gyro_rad_s : array (N, 3)
            True angular velocity of the site in S (MuJoCo ``gyro``).
        accel_m_s2 : array (N, 3)
            True specific force in S (MuJoCo ``accelerometer``).

        Returns
        -------
        ImuSamples
            The samples with times in (previous chunk's last time, t_s[-1]]
            (the first chunk: [t_s[0], t_s[-1]]); possibly none.
        """
        t, w, f = self._check_input(t_s, gyro_rad_s, accel_m_s2)
        p = self.params
        w_f = self._gyro_lp(w) if self._gyro_lp is not None else w
        f_f = self._accel_lp(f) if self._accel_lp is not None else f

        # The sensor's sample grid points in this chunk.
        if self._next_k is None:
            k = math.ceil((t[0] - p.clock_offset_s) / self.sample_period_s)
            while self._grid_time(k - 1) >= t[0]:
                k -= 1
            while self._grid_time(k) < t[0]:
                k += 1
            self._next_k = k
        k_last = math.floor((t[-1] - p.clock_offset_s) / self.sample_period_s)
        while self._grid_time(k_last + 1) <= t[-1]:
            k_last += 1
        while k_last >= self._next_k and self._grid_time(k_last) > t[-1]:
            k_last -= 1
        k = np.arange(self._next_k, k_last + 1, dtype=np.float64)
        self._next_k = max(self._next_k, k_last + 1)
        t_k = p.clock_offset_s + k / self.sample_rate_hz

        # Interpolate the filtered input, bridging from the previous chunk's last point.
        if self._last is not None:
            t_ext = np.concatenate(([self._last[0]], t))
            w_ext = np.vstack([self._last[1], w_f])
            f_ext = np.vstack([self._last[2], f_f])
        else:
            t_ext, w_ext, f_ext = t, w_f, f_f
        self._last = (t[-1], w_f[-1].copy(), f_f[-1].copy())
        # Channel-first (3, M) from here: contiguous rows keep the arithmetic fast.
        w_s = np.stack([np.interp(t_k, t_ext, w_ext[:, i]) for i in range(3)])
        f_s = np.stack([np.interp(t_k, t_ext, f_ext[:, i]) for i in range(3)])

        m = t_k.shape[0]
        x = np.concatenate([_mat3(self.gyro_matrix, w_s) + _mat3(self.gyro_g_sensitivity_rad_s_per_m_s2, f_s),
                            _mat3(self.accel_matrix, f_s)])
        bias = np.repeat(self._turn_on[:, None], m, axis=1)
        if self._stochastic and m:
            # One stream per noise channel, so that chunking does not change
            # which draw goes where, and a channel that is off draws nothing.
            gm, self._gm_state = iir.first_order(self._gm_phi, self._gm_state, self._draw(6, m, self._gm_step))
            rw, self._rw_state = iir.first_order(np.ones(6), self._rw_state, self._draw(12, m, self._rw_step))
            bias += gm
            bias += rw
            x += bias
            x += self._draw(0, m, self._white)
        else:
            x += bias

        scale = self._scale[:, None]
        raw, saturated = _quantise(x, scale)
        if p.quantization_enabled:
            si = raw * scale
        else:
            lo, hi = INT16_MIN * scale, INT16_MAX * scale
            saturated = (x < lo) | (x > hi)
            si = np.maximum(np.minimum(x, hi), lo)
        # Back to samples-first (M, 3) / (M, 6), C-contiguous.
        si, bias = si.T, bias.T
        return ImuSamples(time_s=t_k,
                          gyro_rad_s=np.ascontiguousarray(si[:, :3]),
                          accel_m_s2=np.ascontiguousarray(si[:, 3:]),
                          raw=np.ascontiguousarray(raw.T),
                          gyro_bias_rad_s=np.ascontiguousarray(bias[:, :3]),
                          accel_bias_m_s2=np.ascontiguousarray(bias[:, 3:]),
                          saturated=np.ascontiguousarray(saturated.T))


# ---- files --------------------------------------------------------------------------

# sensor.yaml names the model by the path it had when the run folder format was fixed (now twin/sensor/imu.py):
# the run folders stay byte for byte what they were.
YAML_SOURCE = "twin/imu.py"


def sensor_yaml(params: ImuParams, T_BS: np.ndarray, comment: str = f"MAX21100 ({YAML_SOURCE})") -> str:
    """The run folder's mav0/imu0/sensor.yaml (kalibr / EuRoC style).

    Parameters
    ----------
    params : ImuParams
        The sensor's settings and noise model.
    T_BS : array (4, 4)
        Pose of the sensor frame S in the body frame B (the caller's mounting).
    comment : str
        The ``comment`` line.

    Returns
    -------
    str
        YAML text. The kalibr noise figures are scalars: the largest of the
        three axes (conservative for a filter's tuning). Ranges, bandwidths and
        the bias-instability model follow as extra keys.
    """
    T = np.asarray(T_BS, dtype=float)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise ValueError(f"T_BS must be a finite 4 x 4 matrix, got shape {T.shape}")
    p = params
    rows = ",\n         ".join(", ".join(repr(float(v)) for v in row) for row in T)

    def top(values) -> str:
        return f"{max(values):.6e}"

    return (
        "# General sensor definitions.\n"
        "sensor_type: imu\n"
        f"comment: {comment}\n"
        "# Sensor extrinsics wrt. the body-frame.\n"
        "T_BS:\n"
        "  cols: 4\n"
        "  rows: 4\n"
        f"  data: [{rows}]\n"
        f"rate_hz: {p.odr_hz:g}\n"
        "\n"
        "# inertial sensor noise model parameters (static); largest of x, y, z\n"
        f"gyroscope_noise_density: {top(p.gyro_noise_density_rad_s_rthz)}     # [ rad / s / sqrt(Hz) ]   ( gyro \"white noise\" )\n"
        f"gyroscope_random_walk: {top(p.gyro_random_walk_rad_s2_rthz)}       # [ rad / s^2 / sqrt(Hz) ] ( gyro bias diffusion )\n"
        f"accelerometer_noise_density: {top(p.accel_noise_density_m_s2_rthz)} # [ m / s^2 / sqrt(Hz) ]   ( accel \"white noise\" )\n"
        f"accelerometer_random_walk: {top(p.accel_random_walk_m_s3_rthz)}   # [ m / s^3 / sqrt(Hz) ]   ( accel bias diffusion )\n"
        "\n"
        f"# MAX21100 settings ({YAML_SOURCE})\n"
        f"gyroscope_range_dps: {p.gyro_range_dps}\n"
        f"gyroscope_range_rad_s: {math.radians(p.gyro_range_dps)!r}\n"
        f"gyroscope_scale_rad_s_per_count: {gyro_scale_rad_s(p)!r}\n"
        f"gyroscope_bandwidth_hz: {p.gyro_bandwidth_hz:g}\n"
        f"accelerometer_range_g: {p.accel_range_g}\n"
        f"accelerometer_range_m_s2: {p.accel_range_g * STANDARD_GRAVITY_M_S2!r}\n"
        f"accelerometer_scale_m_s2_per_count: {accel_scale_m_s2(p)!r}\n"
        f"accelerometer_bandwidth_hz: {p.accel_bandwidth_hz:g}\n"
        f"lowpass: {'butterworth_2nd_order' if p.lowpass_enabled else 'off'}\n"
        f"full_scale_counts: {p.full_scale_counts}\n"
        f"clock_drift_ppm: {p.clock_drift_ppm:g}\n"
        f"clock_offset_s: {p.clock_offset_s:g}\n"
        "# bias instability as first-order Gauss-Markov (largest sigma; its correlation time)\n"
        f"gyroscope_bias_sigma: {top(p.gyro_bias_sigma_rad_s)}           # [ rad / s ]\n"
        f"gyroscope_bias_correlation_time: {p.gyro_bias_correlation_time_s[int(np.argmax(p.gyro_bias_sigma_rad_s))]:g}  # [ s ]\n"
        f"accelerometer_bias_sigma: {top(p.accel_bias_sigma_m_s2)}       # [ m / s^2 ]\n"
        f"accelerometer_bias_correlation_time: {p.accel_bias_correlation_time_s[int(np.argmax(p.accel_bias_sigma_m_s2))]:g}  # [ s ]\n"
    )


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return repr(v)
    if isinstance(v, tuple):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(f"cannot write {v!r} to TOML")


def imu_toml(params: ImuParams, header: str = "", comments: dict[str, str] | None = None) -> str:
    """A parameter file in imu.toml's format (one ``[imu]`` table, every key).

    Parameters
    ----------
    params : ImuParams
        The values to write; load_imu reads them back unchanged.
    header : str
        Comment lines for the top of the file (without the ``#``).
    comments : dict, optional
        Per key, a comment line written above it (its origin).

    Returns
    -------
    str
        TOML text.
    """
    comments = comments or {}
    lines = [f"# {line}".rstrip() for line in header.splitlines()]
    lines += ["", "[imu]"]
    for field in dataclasses.fields(ImuParams):
        if getattr(params, field.name) is None:  # an optional key that is absent
            continue
        if field.name in comments:
            lines += [f"# {line}".rstrip() for line in comments[field.name].splitlines()]
        lines.append(f"{field.name} = {_toml_value(getattr(params, field.name))}")
    return "\n".join(lines) + "\n"
