"""The velocity-scheduled PI gain table of the sequence controller (paper Fig. 8).

The paper tuned its PI at 20 speeds over 0.05-15 rad/s with MATLAB's pidtune
on the identified motor model and does not print the result. We tune the
same way with a closed form: the loop plant is L0(s) = G(s)/s (eq. 16: the
command mc drives the velocity, the controller acts on the angle error), and
a PI C(s) = Kp + Ki/s gives crossover wc and phase margin pm when

    phi = -180 deg + pm - angle(L0(j wc)),  Kp = cos(phi)/|L0|,  Ki = -sin(phi) wc/|L0|

with phi, the PI's own phase at wc, in (-90, 0] deg (docs/hardware.md).

The schedule (assets/params/controller.toml, [schedule]): the phase margin
falls from pm_low_deg at the lowest speed to pm_high_deg at the highest,
linearly in log(speed), and at each speed wc is where the plant's phase is
-180 + pm + pi_lag_deg, so that the integral costs pi_lag_deg of phase. Gains
therefore rise with speed: gentle where the rotor creeps (the encoder's
0.38 mrad counts are not amplified into chatter), fast where a step must be
covered in the time left (Algorithm 2's slope).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import brentq

# Eq. (16): G(s) = B0 / (s^2 + A1 s + A0), mc -> rad/s.
G_B0 = 1.1975e6
G_A1 = 576.4353
G_A0 = 1.1053e5


@dataclass(frozen=True)
class Schedule:
    """How the 20-point table is designed (see controller.toml [schedule])."""

    speed_min_rad_s: float
    speed_max_rad_s: float
    points: int
    pm_low_deg: float
    pm_high_deg: float
    pi_lag_deg: float


def plant_velocity(s: complex) -> complex:
    """G(s) of eq. (16)."""
    return G_B0 / (s * s + G_A1 * s + G_A0)


def plant_angle(s: complex) -> complex:
    """L0(s) = G(s)/s: command to angle."""
    return plant_velocity(s) / s


def pi_for(wc_rad_s: float, pm_deg: float) -> tuple[float, float]:
    """(Kp, Ki) giving crossover wc and phase margin pm on L0 (closed form above)."""
    l0 = plant_angle(1j * wc_rad_s)
    phi = np.radians(-180.0 + pm_deg) - np.angle(l0)
    if not (-np.pi / 2 < phi <= 1e-12):
        raise ValueError(f"no PI gives {pm_deg} deg at {wc_rad_s} rad/s (needs {np.degrees(phi):.1f} deg)")
    return float(np.cos(phi) / abs(l0)), float(-np.sin(phi) * wc_rad_s / abs(l0))


def crossover_for(pm_deg: float, pi_lag_deg: float) -> float:
    """The frequency where angle(L0) = -180 + pm + pi_lag [rad/s]."""
    target = np.radians(-180.0 + pm_deg + pi_lag_deg)
    # angle(L0) falls monotonically from -90 deg to -270 deg; unwrap past -180.
    phase = lambda w: np.unwrap([-np.pi / 2, np.angle(plant_angle(1j * w))])[1]  # noqa: E731
    return float(brentq(lambda w: phase(w) - target, 1e-2, 1e5))


def design_table(schedule: Schedule) -> dict[str, np.ndarray]:
    """speeds_rad_s (log-spaced), pm_deg, wc_rad_s, kp_per_rad, ki_per_rad_s."""
    speeds = np.geomspace(schedule.speed_min_rad_s, schedule.speed_max_rad_s, schedule.points)
    f = np.log(speeds / speeds[0]) / np.log(speeds[-1] / speeds[0])
    pm = schedule.pm_low_deg + (schedule.pm_high_deg - schedule.pm_low_deg) * f
    wc = np.array([crossover_for(p, schedule.pi_lag_deg) for p in pm])
    gains = np.array([pi_for(w, p) for w, p in zip(wc, pm)])
    return {"speeds_rad_s": speeds, "pm_deg": pm, "wc_rad_s": wc, "kp_per_rad": gains[:, 0], "ki_per_rad_s": gains[:, 1]}


def complementary_sensitivity(kp: float, ki: float, omega_rad_s: np.ndarray) -> np.ndarray:
    """T(jw) = C L0 / (1 + C L0) with C = Kp + Ki/s (Fig. 9)."""
    s = 1j * np.asarray(omega_rad_s, dtype=float)
    loop = (kp + ki / s) * plant_angle(s)
    return loop / (1.0 + loop)


def bandwidth_hz(kp: float, ki: float) -> float:
    """-3 dB bandwidth of T [Hz]: the first frequency where |T| falls below 1/sqrt(2)."""
    w = np.geomspace(1.0, 1e5, 20000)
    mag = np.abs(complementary_sensitivity(kp, ki, w))
    below = np.flatnonzero(mag < 1 / np.sqrt(2))
    return float(w[below[0]] / (2 * np.pi))


def margins(kp: float, ki: float) -> tuple[float, float]:
    """(crossover [rad/s], phase margin [deg]) of C L0, found numerically."""
    w = np.geomspace(1.0, 1e5, 200000)
    loop = (kp + ki / (1j * w)) * plant_angle(1j * w)
    i = int(np.argmax(np.abs(loop) < 1.0))
    phase = np.degrees(np.unwrap(np.angle(loop)))[i]
    return float(w[i]), float(180.0 + phase)
