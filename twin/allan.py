"""Allan deviation of a run's IMU log: noise figures, a plot and a fitted imu.toml.

    python -m twin.allan RUN                        # RUN/mav0/imu0/data.csv -> RUN/allan/
    python -m twin.allan RUN --out DIR --params assets/params/imu.toml
    python -m twin.allan --bandwidth-figure docs/imu_bandwidth.png

RUN is a run folder (twin or hardware; a --profile static run for noise
analysis) or an EuRoC imu data.csv itself. Written to --out (default
RUN/allan/): allan.csv (the overlapping Allan deviation of the six channels at
octave taus), allan_fit.csv (per channel: white-noise density N, random walk K,
bias instability B, the Gauss-Markov bias read off the hump), allan.png
(log-log, with the fitted lines) and imu_fitted.toml (the --params file with
the noise terms replaced by the fit; load_imu reads it).

--bandwidth-figure draws docs/imu_bandwidth.png instead: the accelerometer of
an IMU 30 mm off the axis under the 10 ms staircase's 100 Hz vibration, at
three of the MAX21100's accelerometer bandwidths (odr/3, odr/9, odr/48),
sampled at 1 kHz phase-locked to the staircase (docs/design.md, Motor).
"""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

import numpy as np


from twin.sensor import allan, imu, imu_config


from twin.runfolder import euroc, layout
from twin.cli import Parser, run_main
from twin.output import atomic_dir, atomic_file, claim_folder
from twin.errors import InputError
from twin.params import default_path

CHANNELS = ("gyro_x", "gyro_y", "gyro_z", "accel_x", "accel_y", "accel_z")
UNITS = ("rad/s",) * 3 + ("m/s^2",) * 3
MIN_SAMPLES = 100
# The ImuParams keys an Allan analysis of a static log replaces.
FITTED_KEYS = (
    "gyro_noise_density_rad_s_rthz", "gyro_bias_sigma_rad_s", "gyro_bias_correlation_time_s",
    "gyro_random_walk_rad_s2_rthz",
    "accel_noise_density_m_s2_rthz", "accel_bias_sigma_m_s2", "accel_bias_correlation_time_s",
    "accel_random_walk_m_s3_rthz",
)


# ---- reading the log --------------------------------------------------------------

def imu_csv_path(source: str | Path) -> Path:
    """The data.csv of a run folder, or the file itself."""
    source = Path(source)
    if source.is_dir():
        path = source / layout.IMU_DATA
        if not path.is_file():
            raise InputError(f"{source}: no {layout.IMU_DATA} in this run folder")
        return path
    if not source.is_file():
        raise InputError(f"{source}: no such run folder or file")
    return source


def read_euroc_imu(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """Timestamps [ns] and the six channels of an EuRoC imu data.csv.

    Parameters
    ----------
    path : str or Path
        A file whose first line is the EuRoC header (twin.runfolder.euroc.EUROC_IMU_HEADER).

    Returns
    -------
    (array (N,) of int64, array (N, 6))
        Evenly spaced samples: gyro rad/s then accelerometer m/s^2.

    Raises
    ------
    InputError
        Wrong header, unreadable rows, too few samples, times that do not
        increase or a gap (the Allan deviation needs evenly spaced samples).
    """
    path = Path(path)
    try:
        with path.open() as f:
            header = f.readline().strip()
    except OSError as e:
        raise InputError(f"{path}: cannot read ({e.strerror})") from None
    except UnicodeDecodeError:
        raise InputError(f"{path}: not a text file (expected a EuRoC imu data.csv)") from None
    if header != euroc.EUROC_IMU_HEADER:
        raise InputError(f"{path}: line 1 is not the EuRoC imu header {euroc.EUROC_IMU_HEADER!r}")
    try:
        table = np.loadtxt(path, delimiter=",", skiprows=1, dtype=np.float64, ndmin=2)
        stamps = np.loadtxt(path, delimiter=",", skiprows=1, usecols=0, dtype=np.int64, ndmin=1)
    except (ValueError, UnicodeDecodeError) as e:
        raise InputError(f"{path}: {str(e).splitlines()[0]}") from None
    if table.shape[0] < MIN_SAMPLES:
        raise InputError(f"{path}: {table.shape[0]} samples; the Allan deviation needs at least {MIN_SAMPLES}")
    if table.shape[1] != 7:
        raise InputError(f"{path}: expected 7 columns (timestamp and six channels), got {table.shape[1]}")
    if not np.all(np.isfinite(table[:, 1:])):
        row = int(np.flatnonzero(~np.all(np.isfinite(table[:, 1:]), axis=1))[0])
        raise InputError(f"{path}: line {row + 2}: empty or non-finite value")
    steps = np.diff(stamps)
    if np.any(steps <= 0):
        raise InputError(f"{path}: line {int(np.flatnonzero(steps <= 0)[0]) + 3}: timestamp does not increase")
    median = float(np.median(steps))
    if np.any(steps > 1.5 * median):
        i = int(np.flatnonzero(steps > 1.5 * median)[0])
        raise InputError(f"{path}: line {i + 3}: gap of {steps[i] / 1e6:g} ms (samples are {median / 1e6:g} ms apart); "
                         "the Allan deviation needs an unbroken log")
    return stamps, table[:, 1:]


# ---- the fitted parameter file ----------------------------------------------------------

def fitted_params(base: imu_config.ImuParams, rate_hz: float, fits: list[allan.NoiseFit],
                  gm: list[tuple[float, float]]) -> tuple[imu_config.ImuParams, list[str]]:
    """The base parameters with the noise terms replaced by the fit, and notes."""
    notes = []
    odr = base.odr_hz
    nearest = min(imu_config.ODRS_HZ, key=lambda f: abs(f / rate_hz - 1))
    if abs(nearest / rate_hz - 1) <= 0.01:
        odr = nearest
    else:
        notes.append(f"the log's rate {rate_hz:.6g} Hz is no MAX21100 ODR; odr_hz kept at {odr:g}")
    divisor = imu_config.accel_bandwidth_divisor(base) or 48
    g, a = fits[:3], fits[3:]
    p = dataclasses.replace(
        base,
        odr_hz=odr,
        accel_bandwidth_hz=odr / divisor,
        gyro_noise_density_rad_s_rthz=tuple(f.white_density for f in g),
        gyro_random_walk_rad_s2_rthz=tuple(f.random_walk for f in g),
        gyro_bias_sigma_rad_s=tuple(s for s, _ in gm[:3]),
        gyro_bias_correlation_time_s=tuple(t for _, t in gm[:3]),
        accel_noise_density_m_s2_rthz=tuple(f.white_density for f in a),
        accel_random_walk_m_s3_rthz=tuple(f.random_walk for f in a),
        accel_bias_sigma_m_s2=tuple(s for s, _ in gm[3:]),
        accel_bias_correlation_time_s=tuple(t for _, t in gm[3:]),
    )
    for name, f in zip(CHANNELS, fits):
        if f.random_walk_is_bound:
            notes.append(f"{name}: the +1/2 slope was not reached; random walk is an upper bound")
        if f.bias_instability_is_bound:
            notes.append(f"{name}: the curve still falls at the longest tau; bias instability is an upper bound")
    return p, notes


def fitted_toml(params: imu_config.ImuParams, source: str, base_path: Path, notes: list[str]) -> str:
    comments = {name: f"fitted: python -m twin.allan {source}" for name in FITTED_KEYS}
    comments["gyro_bias_sigma_rad_s"] += (
        "\nGauss-Markov read off the Allan hump above the white and random-walk lines (twin/sensor/allan.py)")
    header = (f"MAX21100 parameters with the noise terms fitted by `python -m twin.allan {source}`.\n"
              f"Every other value is copied from {base_path}, where its origin is given.\n"
              + "".join(f"note: {n}\n" for n in notes))
    return imu_config.imu_toml(params, header=header, comments=comments)


# ---- outputs ---------------------------------------------------------------------------

def allan_csv(result: allan.AllanDeviation) -> str:
    lines = ["tau_s,clusters," + ",".join(f"{c}_adev" for c in CHANNELS)]
    for j, tau in enumerate(result.tau_s):
        lines.append(f"{float(tau)!r},{result.clusters[j]:.6g}," + ",".join(f"{v:.9e}" for v in result.adev[j]))
    return "\n".join(lines) + "\n"


def fit_csv(fits: list[allan.NoiseFit], gm: list[tuple[float, float]]) -> str:
    lines = ["channel,unit,white_density_unit_rthz,random_walk_unit_s_rthz,random_walk_is_bound,"
             "bias_instability_unit,bias_instability_is_bound,tau_min_s,gm_sigma_unit,gm_correlation_time_s"]
    for name, unit, f, (s, t) in zip(CHANNELS, UNITS, fits, gm):
        lines.append(f"{name},{unit},{f.white_density:.6e},{f.random_walk:.6e},{str(f.random_walk_is_bound).lower()},"
                     f"{f.bias_instability:.6e},{str(f.bias_instability_is_bound).lower()},{f.tau_min_s:g},{s:.6e},{t:.6g}")
    return "\n".join(lines) + "\n"


def _agg():
    from twin import extras

    matplotlib = extras.require("matplotlib", "drawing the Allan deviation")
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: Path) -> None:
    with atomic_file(path, "wb") as f:
        fig.savefig(f, format="png", dpi=120)


def allan_figure(result: allan.AllanDeviation, fits: list[allan.NoiseFit], title: str):
    plt = _agg()
    fig, axes = plt.subplots(1, 2, figsize=(12, 5))
    colors = ("tab:red", "tab:green", "tab:blue")
    for panel, (ax, label, unit) in enumerate(zip(axes, ("gyroscope", "accelerometer"), ("rad/s", "m/s$^2$"))):
        for i in range(3):
            c = 3 * panel + i
            f = fits[c]
            ax.loglog(result.tau_s, result.adev[:, c], "o-", ms=3, color=colors[i], label=f"{'xyz'[i]}")
            ax.loglog(result.tau_s, f.white_line(result.tau_s), ":", color=colors[i], lw=0.9)
            ax.loglog(result.tau_s, f.walk_line(result.tau_s), "--", color=colors[i], lw=0.9)
            ax.plot([f.tau_min_s], [f.adev_min], "s", mfc="none", color=colors[i], ms=8)
        ax.text(0.02, 0.03, "\n".join(
            f"{'xyz'[i]}: N {fits[3 * panel + i].white_density:.3g}, K {fits[3 * panel + i].random_walk:.3g}"
            f"{' (bound)' if fits[3 * panel + i].random_walk_is_bound else ''}, B {fits[3 * panel + i].bias_instability:.3g}"
            for i in range(3)), transform=ax.transAxes, fontsize=8, va="bottom")
        curves = result.adev[:, 3 * panel:3 * panel + 3]
        ax.set_ylim(0.3 * curves.min(), 2.0 * curves.max())  # the lines would stretch it
        ax.set_xlabel(r"$\tau$ [s]")
        ax.set_ylabel(f"Allan deviation [{unit}]")
        ax.set_title(f"{label}: dotted -1/2 line (N at 1 s), dashed +1/2 line (K), square: minimum (0.664 B)", fontsize=8)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(loc="upper right")
    fig.suptitle(title)
    fig.tight_layout()
    return fig


def analyse(args) -> int:
    csv_path = imu_csv_path(args.run)
    base_path = Path(args.params) if args.params else default_path("imu")
    base = imu_config.load_imu(base_path)
    out = claim_folder(Path(args.out) if args.out else (Path(args.run) if Path(args.run).is_dir() else csv_path.parent) / "allan",
                       inputs=(csv_path,))
    stamps, data = read_euroc_imu(csv_path)
    rate_hz = (stamps.size - 1) / ((stamps[-1] - stamps[0]) * 1e-9)
    print(f"read {csv_path}: {stamps.size} samples at {rate_hz:.6g} Hz ({stamps.size / rate_hz:.1f} s)")
    result = allan.overlapping_adev(data, rate_hz)
    fits = [allan.fit_noise(result, c) for c in range(6)]
    gm = [fits[c].gauss_markov(result, c) for c in range(6)]
    params, notes = fitted_params(base, rate_hz, fits, gm)
    # What we write must load back (it goes through the same checks as any file).
    imu_config.check_imu(params, "fitted parameters")
    with atomic_dir(out) as tmp:
        (tmp / "allan.csv").write_text(allan_csv(result))
        (tmp / "allan_fit.csv").write_text(fit_csv(fits, gm))
        (tmp / "imu_fitted.toml").write_text(fitted_toml(params, str(args.run), base_path, notes))
        if not args.no_plot:
            _save(allan_figure(result, fits, f"Overlapping Allan deviation of {csv_path}"), tmp / "allan.png")
    print(f"{'channel':8} {'N [u/rtHz]':>12} {'K [u/s/rtHz]':>14} {'B [u]':>11} {'tau_min s':>10} {'GM sigma':>10} {'GM T s':>8}")
    for name, f, (s, t) in zip(CHANNELS, fits, gm):
        print(f"{name:8} {f.white_density:12.4e} {f.random_walk:13.4e}{'<' if f.random_walk_is_bound else ' '} "
              f"{f.bias_instability:10.4e}{'<' if f.bias_instability_is_bound else ' '} {f.tau_min_s:10.4g} {s:10.3e} {t:8.4g}")
    for n in notes:
        print(f"note: {n}")
    print(f"wrote {out}/allan.csv, allan_fit.csv, imu_fitted.toml" + ("" if args.no_plot else ", allan.png"))
    return 0


# ---- the bandwidth figure (docs/imu_bandwidth.png) -------------------------------------------

STAIRCASE_PERIOD_S = 0.01     # docs/design.md, Motor: the target jumps every 10 ms
LEVER_ARM_M = 0.030           # assets/params/mount.toml: 30 mm from the axis
# assumption, shaped after docs/design.md's "tens of rad/s^2 at 100 Hz and its
# harmonics": after each jump the PI accelerates the rotor and then brakes it;
# two Gaussian pulses of equal area, 0.25 ms wide, 40 rad/s^2 at the peak.
PULSE_PEAK_RAD_S2 = 40.0
PULSE_WIDTH_S = 0.25e-3
PULSE_TIMES_S = (0.6e-3, 2.2e-3)


def staircase_alpha(t_s: np.ndarray) -> np.ndarray:
    """Angular acceleration of the rotor under the 10 ms staircase (synthetic)."""
    phase = np.mod(t_s, STAIRCASE_PERIOD_S)
    alpha = np.zeros_like(t_s)
    for sign, t0 in zip((1.0, -1.0), PULSE_TIMES_S):
        for shift in (-STAIRCASE_PERIOD_S, 0.0, STAIRCASE_PERIOD_S):  # pulses wrapping the period
            alpha += sign * PULSE_PEAK_RAD_S2 * np.exp(-0.5 * ((phase - t0 - shift) / PULSE_WIDTH_S) ** 2)
    return alpha


def bandwidth_figure(path: Path) -> None:
    plt = _agg()
    base = imu_config.load_imu()
    rate = 10000.0
    n = int(2.0 * rate)
    t = np.arange(n) / rate
    a_true = LEVER_ARM_M * staircase_alpha(t)  # tangential, along sensor x (pitch mount)
    accel = np.column_stack([a_true, np.zeros(n), np.full(n, imu_config.STANDARD_GRAVITY_M_S2)])
    gyro = np.zeros((n, 3))
    fig, (ax_t, ax_f) = plt.subplots(2, 1, figsize=(13, 8))
    window = (t >= 1.0) & (t < 1.03)
    ax_t.plot(t[window] * 1e3, a_true[window], color="0.6", lw=1.0, label="true $r\\,\\alpha(t)$ (10 kHz)")
    mean_true = a_true[t >= 1.0].mean()
    settings = [(3, "tab:red"), (9, "tab:orange"), (48, "tab:blue")]
    rows = []
    for divisor, color in settings:
        # Noise and constant errors off, so that what is left is the filter and sampling.
        p = dataclasses.replace(imu_config.ideal(base), lowpass_enabled=True, quantization_enabled=True,
                                odr_hz=1000.0, accel_bandwidth_hz=1000.0 / divisor)
        s = imu.Max21100(p, np.random.default_rng(0), input_rate_hz=rate).process(t, gyro, accel)
        keep = s.time_s >= 1.0  # past the filter's start
        ts, ax = s.time_s[keep], s.accel_m_s2[keep, 0]
        w = (ts < 1.03)
        ax_t.step(ts[w] * 1e3, ax[w], where="post", color=color, lw=1.4,
                  label=f"accel x, bandwidth odr/{divisor} = {1000.0 / divisor:.1f} Hz")
        ax_t.plot(ts[w] * 1e3, ax[w], "o", color=color, ms=3)
        spectrum = np.abs(np.fft.rfft(ax)) / ax.size
        spectrum[1:(ax.size + 1) // 2] *= 2  # one-sided; the Nyquist bin is not doubled
        freqs = np.fft.rfftfreq(ax.size, 1e-3)
        rows.append((divisor, color, freqs, spectrum, ax.mean()))
    ax_t.set_xlabel("time [ms]")
    ax_t.set_ylabel("specific force along x [m/s$^2$]")
    ax_t.set_title("IMU 30 mm off the axis, 10 ms staircase: 1 kHz samples phase-locked to the steps")
    ax_t.grid(True, alpha=0.3)
    ax_t.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    harmonics = np.arange(0, 501, 100)
    width = 18
    for j, (divisor, color, freqs, spectrum, mean) in enumerate(rows):
        amp = [abs(mean) if h == 0 else spectrum[np.argmin(np.abs(freqs - h))] for h in harmonics]
        ax_f.bar(harmonics + (j - 1) * width, amp, width=width, color=color,
                 label=f"odr/{divisor}: aliased offset {mean * 1e3:+.1f} mm/s$^2$ ({mean / imu_config.accel_scale_m_s2(base):+.0f} counts)")
    true_spec = np.abs(np.fft.rfft(a_true[t >= 1.0])) / (t >= 1.0).sum()
    true_spec[1:((t >= 1.0).sum() + 1) // 2] *= 2
    true_freqs = np.fft.rfftfreq((t >= 1.0).sum(), 1 / rate)
    true_amp = [abs(mean_true) if h == 0 else true_spec[np.argmin(np.abs(true_freqs - h))] for h in harmonics]
    ax_f.plot(harmonics, true_amp, "k_", ms=20, mew=2, label="true input (its mean is 0)")
    ax_f.set_yscale("log")
    ax_f.set_ylim(1e-5, 1.0)
    ax_f.set_xlabel("frequency of the 1 kHz samples [Hz] (0 Hz: |mean|, the aliased 1 kHz, 2 kHz... harmonics)")
    ax_f.set_ylabel("amplitude [m/s$^2$]")
    ax_f.set_title("What reaches the output: wide bandwidths pass the 100 Hz harmonics and alias those at "
                   "multiples of the ODR into an offset", fontsize=9)
    ax_f.grid(True, which="both", alpha=0.3)
    ax_f.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    fig.suptitle("MAX21100 accelerometer bandwidth against the 10 ms staircase vibration "
                 "(2nd-order Butterworth, 2 g range, noise off)", fontsize=10)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    _save(fig, path)
    print(f"wrote {path}")
    for divisor, _, _, _, mean in rows:
        print(f"bandwidth odr/{divisor:<2} = {1000.0 / divisor:6.1f} Hz: mean of the samples {mean:+.5f} m/s^2")


def main(argv=None) -> int:
    parser = Parser(description=__doc__.splitlines()[0])
    parser.add_argument("run", nargs="?", help="run folder (or its mav0/imu0/data.csv)")
    parser.add_argument("--out", default=None, help="output folder (default RUN/allan)")
    parser.add_argument("--params", default=None, help="IMU parameter file whose other values the fitted file keeps "
                                                       "(default assets/params/imu.toml)")
    parser.add_argument("--no-plot", action="store_true", help="skip allan.png")
    parser.add_argument("--bandwidth-figure", metavar="PNG", default=None,
                        help="draw the staircase-vibration bandwidth figure instead (docs/imu_bandwidth.png)")
    args = parser.parse_args(argv)
    if args.bandwidth_figure:
        bandwidth_figure(Path(args.bandwidth_figure))
        return 0
    if not args.run:
        raise InputError("give a run folder (or an imu data.csv), or --bandwidth-figure PNG")
    return analyse(args)


if __name__ == "__main__":
    sys.exit(run_main(main))
