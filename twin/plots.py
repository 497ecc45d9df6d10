"""Figures (PNG, matplotlib with the Agg backend). Imported only by commands that draw."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from twin.cli import atomic_file  # noqa: E402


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

    from twin import tuning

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
