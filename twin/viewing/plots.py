"""Figures (PNG, matplotlib with the Agg backend). Imported only by commands that draw."""

from __future__ import annotations

from pathlib import Path

from twin import extras
from twin.errors import InputError
from twin.output import atomic_file

matplotlib = extras.require("matplotlib", "drawing a figure")
matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


def save(fig, path: str | Path, dpi: int = 120) -> None:
    """Write a figure atomically (a killed process leaves no half-written PNG)."""
    with atomic_file(path, "wb") as f:
        fig.savefig(f, format="png", dpi=dpi)
    plt.close(fig)


def ship_motion_figure(profiles: dict, wave: str):
    """Pitch and roll responses (and heave) like the paper's Fig. 4 (regular) / Fig. 5 (irregular)."""
    fig, axes = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    names = {"pitch": r"pitch $\theta_p$", "roll": r"roll $\varphi_r$"}
    for ax, axis in zip(axes, ("pitch", "roll")):
        p = profiles[axis]
        ax.plot(p.time_s, p.angle_rad, color="tab:blue", label=f"{names[axis]} [rad]")
        ax.set_ylabel("angle [rad]")
        ax.grid(True, alpha=0.3)
        if p.heave_m is not None:
            twin_ax = ax.twinx()
            twin_ax.plot(p.time_s, p.heave_m, color="tab:orange", alpha=0.6, lw=0.9, label="heave [m]")
            twin_ax.set_ylabel("heave [m]", color="tab:orange")
        ax.set_title(f"{axis}, {wave} wave input")
        ax.legend(loc="upper left")
    axes[-1].set_xlabel("time [s]")
    seed = profiles["pitch"].meta.get("seed")
    fig.suptitle(f"Ship model response, {wave} waves" + (f" (seed {seed})" if seed is not None else ""))
    fig.tight_layout()
    return fig


def profile_figure(profile, title: str):
    """A resampled user profile: angle, rate and acceleration of the 10 ms table."""
    fig, axes = plt.subplots(3, 1, figsize=(9, 6), sharex=True)
    for ax, (values, label) in zip(
        axes,
        ((profile.angle_rad, "angle [rad]"), (profile.rate_rad_s, "rate [rad/s]"), (profile.accel_rad_s2, "accel [rad/s$^2$]")),
    ):
        ax.plot(profile.time_s, values, lw=1.0)
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
    axes[-1].set_xlabel("time [s]")
    fig.suptitle(f"Motion profile from {title} (10 ms table)")
    fig.tight_layout()
    return fig


# A --plot of more table rows than this is refused: 28 h of table, more points than a figure can show,
# and gigabytes to hold.
PROFILE_PLOT_MAX_ROWS = 10_000_000


def check_profile_plot(source) -> None:
    """Refuse to draw a table of more than PROFILE_PLOT_MAX_ROWS rows (a twin.sea.profile.TableSource)."""
    from twin.sea.profile import TABLE_STEP_S

    if source.n_rows > PROFILE_PLOT_MAX_ROWS:
        raise InputError(f"--plot draws at most {PROFILE_PLOT_MAX_ROWS} table rows "
                         f"({PROFILE_PLOT_MAX_ROWS * TABLE_STEP_S / 3600:g} h); this profile has {source.n_rows}")


def profile_plot(source, input_name: str | None, axis: str, wave: str, duration_s: float, seed: int = 0,
                 ship_path=None, waves_path=None, spectrum: str | None = None):
    """The figure of ``python -m twin.profile --plot``: a user's resampled profile, or the ship model's pitch and roll.

    Parameters
    ----------
    source : twin.sea.profile.TableSource
        The profile being written (:func:`check_profile_plot` first).
    input_name : str or None
        The user's CSV it was resampled from; None for the ship model.
    axis, wave, duration_s, seed, ship_path, waves_path, spectrum
        The ship model's arguments (twin.sea.profile.model_profile): the other
        axis is computed with them, to be drawn beside ``source``.
    """
    from twin.sea.profile import model_profile

    if input_name:
        return profile_figure(source.whole(), input_name)
    other = "roll" if axis == "pitch" else "pitch"
    both = {axis: source.whole(),
            other: model_profile(other, wave, duration_s, seed, ship_path, waves_path, spectrum)}
    return ship_motion_figure(both, wave)

def gain_table_figure(table: dict):
    """Kp and Ki against speed, like the paper's Fig. 8."""
    fig, axes = plt.subplots(2, 1, figsize=(8, 5.5), sharex=True)
    v = table["speeds_rad_s"]
    axes[0].plot(v, table["kp_per_rad"], "o-", ms=4)
    axes[0].set_ylabel("$K_p$ [command/rad]")
    axes[1].plot(v, table["ki_per_rad_s"], "o-", ms=4, color="tab:red")
    axes[1].set_ylabel("$K_i$ [command/(rad s)]")
    axes[1].set_xlabel("speed [rad/s]")
    for ax in axes:
        ax.set_xscale("log")
        ax.grid(True, which="both", alpha=0.3)
    fig.suptitle("Velocity-scheduled PI gains (20 points, 0.05-15 rad/s)")
    fig.tight_layout()
    return fig


def complementary_figure(table: dict, speeds=(0.05, 7.5, 15.0)):
    """|T(jw)| and its phase at three speeds, like the paper's Fig. 9."""
    import numpy as np

    from twin.rig import tuning

    f_hz = np.geomspace(0.1, 1000, 800)
    fig, (mag_ax, ph_ax) = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    for speed in speeds:
        kp = float(np.interp(speed, table["speeds_rad_s"], table["kp_per_rad"]))
        ki = float(np.interp(speed, table["speeds_rad_s"], table["ki_per_rad_s"]))
        t = tuning.complementary_sensitivity(kp, ki, 2 * np.pi * f_hz)
        bw = tuning.bandwidth_hz(kp, ki)
        mag_ax.semilogx(f_hz, 20 * np.log10(np.abs(t)), label=f"{speed:g} rad/s (bandwidth {bw:.0f} Hz)")
        ph_ax.semilogx(f_hz, np.degrees(np.unwrap(np.angle(t))))
    mag_ax.axhline(-3, color="grey", ls=":", lw=0.8)
    mag_ax.set_ylabel("|T| [dB]")
    mag_ax.set_ylim(-40, 10)
    mag_ax.legend()
    ph_ax.set_ylabel("phase [deg]")
    ph_ax.set_xlabel("frequency [Hz]")
    for ax in (mag_ax, ph_ax):
        ax.grid(True, which="both", alpha=0.3)
    fig.suptitle("Complementary sensitivity of the PI loop on eq. (16)")
    fig.tight_layout()
    return fig


def tracking_panel(run_dir: str | Path) -> dict:
    """One run folder's panel of :func:`tracking_figure`: its trace.csv's tracking columns, labelled with its MAXE.

    Raises
    ------
    InputError
        Not a run folder, or a trace without a reference (an open-loop run).
    """
    from twin.rig import metrics
    from twin.runfolder.rundata import read_tracking
    from twin.runfolder.runs import read_meta

    meta = read_meta(run_dir)
    cols = read_tracking(run_dir)
    if not (cols["reference_rad"] == cols["reference_rad"]).all():
        raise InputError(f"{run_dir}: trace.csv has no reference (an open-loop run?)")
    m = metrics.tracking(cols["angle_rad"] - cols["reference_rad"])
    label = f"{meta.get('axis')} {meta.get('profile')} ({meta.get('source')}): MAXE {m['maxe_rad']:.4f} rad"
    return {"label": label, **cols}

def tracking_figure(runs: list[dict], title: str):
    """Reference and rotor angle, and their difference, per run, like the paper's Figs. 10 and 11.

    Each run is a dict with label, time_s, reference_rad, angle_rad.
    """
    import numpy as np

    fig, axes = plt.subplots(2, len(runs), figsize=(5.5 * len(runs), 6), sharex=True, squeeze=False)
    for j, r in enumerate(runs):
        top, bottom = axes[0, j], axes[1, j]
        top.plot(r["time_s"], r["reference_rad"], "r--", lw=1.2, label="reference")
        top.plot(r["time_s"], r["angle_rad"], "g-", lw=0.9, label="twin output")
        top.set_title(r["label"])
        top.set_ylabel("angle [rad]")
        top.legend(loc="upper right")
        err = np.asarray(r["angle_rad"]) - np.asarray(r["reference_rad"])
        bottom.plot(r["time_s"], err, lw=0.6)
        bottom.set_ylabel("error [rad]")
        bottom.set_xlabel("time [s]")
        for ax in (top, bottom):
            ax.grid(True, alpha=0.3)
    fig.suptitle(title)
    fig.tight_layout()
    return fig


def imu_panel(run_dir: str | Path) -> dict:
    """One run folder's panel of :func:`imu_figure`, read by twin.runfolder.rundata.read_run.

    Time starts at the first IMU sample; the gyro's limit is the range the
    run's meta.json records (250 deg/s when it records none).

    Raises
    ------
    InputError
        Not a run folder, or one without IMU samples.
    """
    import numpy as np

    from twin.runfolder.layout import IMU_DATA
    from twin.runfolder.rundata import read_run

    run = read_run(run_dir)
    if run.imu is None or len(run.imu.time_s) == 0:
        raise InputError(f"{run_dir}: no {IMU_DATA}" if run.imu is None else f"{run_dir}: no samples in {IMU_DATA}")
    meta = run.meta
    gyro_range_dps = ((meta.get("params") or {}).get("imu") or {}).get("gyro_range_dps", 250)
    return {
        "label": f"{meta.get('axis')} {meta.get('profile')} ({meta.get('source')})",
        "axis": run.axis,
        "time_s": run.imu.time_s - run.imu.time_s[0],
        "gyro_rad_s": run.imu.gyro_rad_s,
        "accel_m_s2": run.imu.accel_m_s2,
        "gyro_limit_rad_s": np.radians(gyro_range_dps),
    }

def imu_figure(runs: list[dict], title: str):
    """Gyro and accelerometer outputs per run, like the paper's Fig. 12.

    Each run: label, axis ('pitch' or 'roll'), time_s, gyro_rad_s (M, 3),
    accel_m_s2 (M, 3), gyro_limit_rad_s. Shown: the gyro axis along the motor
    axis (pitch: y, roll: x) and the two accelerometer axes in the plane of
    rotation (pitch: x and z, roll: y and z).
    """
    import numpy as np

    fig, axes = plt.subplots(3, len(runs), figsize=(4.6 * len(runs), 7.5), sharex="col", squeeze=False)
    for j, r in enumerate(runs):
        g_axis, a_axes = (1, (0, 2)) if r["axis"] == "pitch" else (0, (1, 2))
        t = r["time_s"]
        ax = axes[0, j]
        ax.plot(t, np.degrees(r["gyro_rad_s"][:, g_axis]), lw=0.6)
        lim = np.degrees(r["gyro_limit_rad_s"])
        ax.axhline(lim, color="r", ls=":", lw=0.8)
        ax.axhline(-lim, color="r", ls=":", lw=0.8)
        ax.set_ylim(-1.1 * max(lim, 1.0), 1.1 * max(lim, 1.0)) if np.max(np.abs(r["gyro_rad_s"][:, g_axis])) > 0.5 * r["gyro_limit_rad_s"] else None
        ax.set_ylabel(f"gyro {'xyz'[g_axis]} [deg/s]")
        ax.set_title(r["label"])
        for row, a in zip((1, 2), a_axes):
            axes[row, j].plot(t, r["accel_m_s2"][:, a], lw=0.6, color="tab:green")
            axes[row, j].set_ylabel(f"accel {'xyz'[a]} [m/s$^2$]")
        axes[2, j].set_xlabel("time [s]")
        for ax in axes[:, j]:
            ax.grid(True, alpha=0.3)
    fig.suptitle(title)
    fig.tight_layout()
    return fig


def bandwidth_figure(runs: list, window_s: tuple[float, float], title: str):
    """Tangential accelerometer output of twin runs at several bandwidth settings, over a short window.

    Parameters
    ----------
    runs : list of twin.validation.imu_bandwidth.BandwidthRun
        One per setting, all of the same run (its MuJoCo accelerometer drawn
        from the first).
    window_s : (float, float)
        The span of time drawn.
    title : str
        Figure title.
    """

    def label(r) -> str:
        return f"odr/{r.divisor} = {r.bandwidth_hz:.1f} Hz: ripple {r.ripple_m_s2 * 1e3:.0f} mm/s$^2$ rms"

    fig, (ax, ax_mean) = plt.subplots(2, 1, figsize=(10, 7), gridspec_kw={"height_ratios": [2, 1]})
    for r in runs:
        a = 0 if r.axis == "pitch" else 1
        keep = (r.time_s >= window_s[0]) & (r.time_s <= window_s[1])
        ax.step(r.time_s[keep] * 1e3, r.accel_m_s2[keep, a], where="post", lw=1.0, label=label(r))
    if runs:
        r = runs[0]
        keep = (r.truth_time_s >= window_s[0]) & (r.truth_time_s <= window_s[1])
        ax.plot(r.truth_time_s[keep] * 1e3, r.truth_accel_m_s2[keep], color="grey", lw=0.8, label="MuJoCo accelerometer, 10 kHz")
    ax.set_xlabel("time [ms]")
    ax.set_ylabel("tangential specific force [m/s$^2$]")
    ax.legend(fontsize=8, loc="upper right")
    ax.grid(True, alpha=0.3)
    labels = [label(r) for r in runs]
    ripple = [r.ripple_m_s2 for r in runs]
    ax_mean.bar(range(len(runs)), ripple, color=[f"C{i}" for i in range(len(runs))])
    ax_mean.set_xticks(range(len(runs)), labels, fontsize=8)
    ax_mean.set_yscale("log")
    ax_mean.set_ylabel("staircase ripple in the\n1 kHz output, rms [m/s$^2$]")
    ax_mean.grid(True, alpha=0.3)
    fig.suptitle(title)
    fig.tight_layout()
    return fig


def robustness_figure(worst: list[dict], title: str):
    """Worst MAXE over profiles and cogging phases, as maps over friction x cogging, one per encoder noise (twin.validation.robustness)."""
    import numpy as np
    from matplotlib.colors import LogNorm

    noises = sorted({w["encoder_noise_rad"] for w in worst})
    fr = sorted({w["friction_n_m"] for w in worst})
    cg = sorted({w["cogging_n_m"] for w in worst})
    fig, axes = plt.subplots(1, len(noises), figsize=(4.2 * len(noises) + 1.2, 3.8), squeeze=False)
    norm = LogNorm(vmin=1e-3, vmax=1.0)
    for ax, n in zip(axes[0], noises):
        grid = np.full((len(cg), len(fr)), np.nan)
        notes = {}
        for w in worst:
            if w["encoder_noise_rad"] == n and w["inl_rad"] == worst[0]["inl_rad"]:
                i, j = cg.index(w["cogging_n_m"]), fr.index(w["friction_n_m"])
                grid[i, j] = w["maxe_rad"]
                notes[i, j] = f"{w['maxe_rad']:.3f}\n{w['held']}/{w['cases']}\n{w['slip_s'] * 1e3:.0f} ms"
        im = ax.imshow(grid, origin="lower", cmap="RdYlGn_r", norm=norm, aspect="auto")
        for (i, j), text in notes.items():
            ax.text(j, i, text, ha="center", va="center", fontsize=7)
        ax.set_xticks(range(len(fr)), [f"{f * 1e3:g}" for f in fr])
        ax.set_yticks(range(len(cg)), [f"{c * 1e3:g}" for c in cg])
        ax.set_xlabel("Coulomb friction [mN m]")
        ax.set_ylabel("cogging amplitude [mN m]")
        ax.set_title(f"encoder noise {n * 1e3:g} mrad rms")
    bar = fig.colorbar(im, ax=axes[0].tolist(), label="worst MAXE [rad]")
    bar.ax.axhline(0.012, color="k", lw=1.5)  # the paper's bound (Table III: MAXE < 0.012 rad)
    bar.ax.text(1.6, 0.012, " 0.012", va="center", fontsize=7, transform=bar.ax.get_yaxis_transform())
    fig.suptitle(f"{title}: worst MAXE, runs holding (MAXE < 0.012 rad, slip < 20 ms), worst slip", fontsize=10)
    return fig


def identification_figure(result, reference=None, title: str = ""):
    """A figure like the paper's Fig. 7: the sweep response and the fit's Bode plot.

    Top: measured velocity and the fitted model's response over the sweep.
    Bottom: magnitude and phase of the fit and of ``reference`` over 1-10 Hz.

    Parameters
    ----------
    result : twin.validation.identify.FitResult
        The fit.
    reference : twin.validation.identify.SecondOrderModel, optional
        Default: eq. (16).
    title : str, optional
        Figure title.
    """
    import numpy as np

    from twin.validation.identify import EQ16

    reference = EQ16 if reference is None else reference
    tr = result.trace
    f = np.logspace(0.0, 1.0, 200)
    g_fit, g_ref = result.model.response(f), reference.response(f)
    fig = plt.figure(figsize=(10, 7), layout="constrained")
    grid = fig.add_gridspec(2, 2, height_ratios=[1.2, 1])
    ax = fig.add_subplot(grid[0, :])
    ax.plot(tr.time_s, tr.rate_rad_s, color="tab:blue", lw=0.6, label=f"measured ({tr.velocity_source})")
    ax.plot(tr.time_s, result.fitted_rad_s, color="tab:red", lw=0.6, ls="--", label="fitted model")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("velocity [rad/s]")
    ax.set_xlim(tr.time_s[0], tr.time_s[-1])
    peak = max(float(np.max(np.abs(tr.rate_rad_s))), 1e-9)
    ax.set_ylim(-1.1 * peak, 1.5 * peak)  # room for the legend above the sweep
    ax.legend(loc="upper right", ncol=2)
    ax.set_title("open-loop sweep response")
    m = result.model
    fit_label = f"fit: {m.b0:.5g} / (s² + {m.a1:.5g} s + {m.a0:.5g})"
    ref_label = f"eq. (16): {reference.b0:.5g} / (s² + {reference.a1:.7g} s + {reference.a0:.5g})"
    ax_mag = fig.add_subplot(grid[1, 0])
    ax_mag.semilogx(f, 20 * np.log10(np.abs(g_ref)), color="k", lw=2.5, alpha=0.35, label=ref_label)
    ax_mag.semilogx(f, 20 * np.log10(np.abs(g_fit)), color="tab:red", ls="--", label=fit_label)
    ax_mag.set_xlabel("frequency [Hz]")
    ax_mag.set_ylabel("magnitude [dB re 1 rad/s per unit]")
    ax_mag.legend(loc="lower left", fontsize=7)
    ax_ph = fig.add_subplot(grid[1, 1])
    ax_ph.semilogx(f, np.degrees(np.angle(g_ref)), color="k", lw=2.5, alpha=0.35, label="eq. (16)")
    ax_ph.semilogx(f, np.degrees(np.angle(g_fit)), color="tab:red", ls="--", label="fit")
    ax_ph.set_xlabel("frequency [Hz]")
    ax_ph.set_ylabel("phase [deg]")
    ax_ph.legend(loc="lower left", fontsize=7)
    for a in (ax_mag, ax_ph):
        a.grid(True, which="both", alpha=0.3)
        a.set_xlim(1.0, 10.0)
    if title:
        fig.suptitle(title)
    return fig


def definitions_figure(repeats: list[dict], definitions, window_s: tuple[float, float], title: str):
    """The tracking error over one wave cycle under each of Table III's candidate readings (twin.validation.table3).

    repeats: one profile's runs (table3.ensemble_repeats' rows); definitions: the (angle, reference) pairs to draw,
    one panel each, a single run's error in grey and the ensemble average's in colour.
    """
    import numpy as np

    n = min(len(r["time_s"]) for r in repeats)
    t = repeats[0]["time_s"][:n]
    keep = (t >= window_s[0]) & (t <= window_s[1])
    fig, axes = plt.subplots(len(definitions), 1, figsize=(9, 2.2 * len(definitions)), sharex=True, squeeze=False)
    for ax, (angle, reference) in zip(axes[:, 0], definitions):
        ref = repeats[0][reference][:n]
        single = repeats[0][angle][:n] - ref
        mean = np.mean([r[angle][:n] for r in repeats], axis=0) - ref
        ax.plot(t[keep], single[keep], color="0.6", lw=0.6, label="one run")
        ax.plot(t[keep], mean[keep], lw=1.0, label=f"average of {len(repeats)} runs")
        m = np.abs(mean[keep])
        ax.set_title(f"{'true' if angle == 'angle_rad' else 'encoder'} angle vs {reference} reference: "
                     f"MAXE/MAE {m.max() / m.mean():.2f}, RMSE/MAE {np.sqrt(np.mean(m ** 2)) / m.mean():.3f} (this cycle)", fontsize=9)
        ax.set_ylabel("error [rad]")
        ax.grid(True, alpha=0.3)
    axes[0, 0].legend(loc="upper right", fontsize=8)
    axes[-1, 0].set_xlabel("time [s]")
    fig.suptitle(title)
    fig.tight_layout()
    return fig


def slip_figure(curves: list, title: str):
    """Schedule slip against time, one curve per (label, time_s, slip_s) (twin.runfolder.rundata.slip_s)."""
    fig, ax = plt.subplots(figsize=(8, 4))
    for label, t, slip in curves:
        ax.plot(t, slip * 1e3, lw=1.0, label=label)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("slip [ms]")
    ax.grid(True, alpha=0.3)
    ax.legend()
    ax.set_title(title)
    fig.tight_layout()
    return fig


def phase_draws_figure(rows: dict, paper: dict, regular: dict, spectra: list, title: str):
    """Table III's irregular rows over the phase draws (twin.validation.table3_draws), beside the paper's.

    rows: axis -> one metrics dict per draw (draw 0 first, the twin's shipped table); paper: table3's
    PAPER_TABLE_III; regular: {"twin": ..., "paper": ...} the regular rows' roll / pitch ratios per metric;
    spectra: (label, draws x 2 array of roll / pitch mean and largest |rate|) per spectrum.
    """
    import numpy as np

    metrics = ("mae_rad", "maxe_rad", "rmse_rad")
    names = ("MAE", "MAXE", "RMSE")
    colours = {"pitch": "tab:blue", "roll": "tab:orange"}
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.6), gridspec_kw={"width_ratios": [1.3, 1.0, 1.2]})
    ax = axes[0]
    ax.axhspan(0.85, 1.15, color="0.9", label="within 15 % of the paper")
    for i, m in enumerate(metrics):
        for j, axis in enumerate(("pitch", "roll")):
            x = 3 * i + j + np.linspace(-0.2, 0.2, len(rows[axis]))
            v = np.array([r[m] for r in rows[axis]]) / paper[("irregular", axis)][m]
            ax.plot(x, v, "o", ms=3.5, color=colours[axis], alpha=0.7, label=f"{axis}, one draw each" if i == 0 else None)
            ax.plot(x[0], v[0], "o", ms=9, mfc="none", color="black", label="draw 0 (twin.paper's)" if i == j == 0 else None)
    ax.axhline(1.0, color="black", lw=0.8)
    ax.set_yscale("log")
    ax.set_xticks([3 * i + 0.5 for i in range(3)], names)
    ax.set_ylabel("twin / paper (irregular rows)")
    ax.set_title("irregular rows, one phase draw per dot", fontsize=10)
    ax.legend(fontsize=7, loc="upper left")
    ax.grid(True, axis="y", alpha=0.3)

    ax = axes[1]
    draws = [{m: r[m] / p[m] for m in metrics} for p, r in zip(rows["pitch"], rows["roll"])]
    for i, m in enumerate(metrics):
        x = i + np.linspace(-0.15, 0.15, len(draws))
        ax.plot(x, [d[m] for d in draws], "o", ms=3.5, color="tab:green", alpha=0.7,
                label="twin irregular, same phases on both" if i == 0 else None)
        irr = paper[("irregular", "roll")][m] / paper[("irregular", "pitch")][m]
        ax.plot([i - 0.3, i + 0.3], [irr] * 2, color="black", lw=2, label="paper irregular" if i == 0 else None)
        ax.plot(i + 0.4, regular["twin"][m], "D", color="tab:purple", label="twin regular" if i == 0 else None)
        ax.plot([i + 0.3, i + 0.5], [regular["paper"][m]] * 2, color="tab:purple", lw=2, ls=":",
                label="paper regular" if i == 0 else None)
    ax.set_xticks(range(3), names)
    ax.set_ylabel("roll / pitch")
    ax.set_title("roll's errors over pitch's", fontsize=10)
    ax.legend(fontsize=7, loc="lower left")
    ax.grid(True, axis="y", alpha=0.3)

    ax = axes[2]
    for k, (label, r) in enumerate(spectra):
        for j, (what, marker) in enumerate((("mean |rate|", "o"), ("largest |rate|", "s"))):
            lo, mid, hi = np.percentile(r[:, j], [5, 50, 95])
            ax.errorbar(k + 0.15 * (2 * j - 1), mid, yerr=[[mid - lo], [hi - mid]], fmt=marker, color=("tab:green", "tab:olive")[j],
                        capsize=3, label=f"{what}: median, 5-95 % of draws" if k == 0 else None)
    pm = paper[("irregular", "roll")]["mae_rad"] / paper[("irregular", "pitch")]["mae_rad"]
    px = paper[("irregular", "roll")]["maxe_rad"] / paper[("irregular", "pitch")]["maxe_rad"]
    ax.axhline(pm, color="black", lw=1.5, label=f"paper irregular MAE ratio {pm:.2f}")
    ax.axhline(px, color="black", lw=1.5, ls="--", label=f"paper irregular MAXE ratio {px:.2f}")
    ax.set_xticks(range(len(spectra)), [s[0] for s in spectra], fontsize=7, rotation=20)
    ax.set_ylabel("roll / pitch of the profile's rate")
    ax.set_title("the profiles alone, other spectra", fontsize=10)
    ax.legend(fontsize=7, loc="lower right")
    ax.grid(True, axis="y", alpha=0.3)
    fig.suptitle(title, fontsize=11)
    fig.tight_layout()
    return fig
