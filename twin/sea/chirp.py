"""The paper's identification input: an open-loop sine sweep, 1 Hz to 10 Hz over 20 s.

Section V of the paper applies "a sweep function ... over a duration of 20
seconds, sweeping from 1 Hz to 10 Hz" to the motor in open loop and fits eq.
(16) to the response. The paper does not give the sweep's amplitude or law;
this module uses a linear frequency sweep starting from zero phase, so the
command starts at 0 (no step at t = 0) and, having run a whole number of cycles
((f0 + f1) / 2 * duration = 110), ends at 0.

Amplitude: 0.25 units of mc (1.25 V at the terminals, a tenth of the supply,
so the motor stays far from saturation). With eq. (16)'s DC gain of 10.8
rad/s per unit the velocity peaks at 2.7 rad/s at 1 Hz, large against the
0.08 rad/s rms noise of the 14-bit encoder differentiated at 1 kHz; the angle,
which starts at rest and swings to one side during the first, slowest cycles,
peaks at 0.78 rad (both figures simulated on the twin). Open loop nothing holds
the angle, so a much larger amplitude would swing the rotor, and the IMU's
cable, round.
"""

from __future__ import annotations

import math

import numpy as np

from twin.errors import InputError

CHIRP_AMPLITUDE = 0.25  # units of mc; see the module docstring
CHIRP_F0_HZ = 1.0  # paper, section V
CHIRP_F1_HZ = 10.0  # paper, section V
CHIRP_DURATION_S = 20.0  # paper, section V


def chirp_command(t_s, amplitude: float = CHIRP_AMPLITUDE, f0_hz: float = CHIRP_F0_HZ,
                  f1_hz: float = CHIRP_F1_HZ, duration_s: float = CHIRP_DURATION_S):
    """Motor command mc of a linear sine sweep.

    mc(t) = amplitude * sin(2 pi (f0 t + (f1 - f0) t^2 / (2 T))) for
    0 <= t <= T, and 0 outside; the instantaneous frequency runs linearly
    from f0 to f1.

    Parameters
    ----------
    t_s : float or array_like
        Time since the sweep started, in seconds.
    amplitude : float, optional
        Peak command, in units of mc.
    f0_hz, f1_hz : float, optional
        Start and end frequency.
    duration_s : float, optional
        Sweep length T.

    Returns
    -------
    float or np.ndarray
        mc, a float for a scalar ``t_s``, else an array of its shape.

    Raises
    ------
    InputError
        Non-positive frequency or duration, or a non-finite amplitude.
    """
    if not (f0_hz > 0 and f1_hz > 0 and duration_s > 0):
        raise InputError(f"chirp: frequencies and duration must be positive, got "
                         f"f0={f0_hz!r} Hz, f1={f1_hz!r} Hz, duration={duration_s!r} s")
    if not math.isfinite(amplitude):
        raise InputError(f"chirp: amplitude must be finite, got {amplitude!r}")
    t = np.asarray(t_s, dtype=float)
    phase_rad = 2.0 * np.pi * (f0_hz * t + (f1_hz - f0_hz) * t * t / (2.0 * duration_s))
    mc = np.where((t >= 0.0) & (t <= duration_s), amplitude * np.sin(phase_rad), 0.0)
    return float(mc) if mc.ndim == 0 else mc


def chirp_frequency_hz(t_s, f0_hz: float = CHIRP_F0_HZ, f1_hz: float = CHIRP_F1_HZ,
                       duration_s: float = CHIRP_DURATION_S):
    """Instantaneous frequency of the sweep, f0 + (f1 - f0) t / T (for plots).

    Parameters
    ----------
    t_s : float or array_like
        Time since the sweep started, in seconds (clipped to [0, T]).
    f0_hz, f1_hz : float, optional
        Start and end frequency.
    duration_s : float, optional
        Sweep length T.

    Returns
    -------
    float or np.ndarray
        Frequency in Hz.
    """
    t = np.clip(np.asarray(t_s, dtype=float), 0.0, duration_s)
    f = f0_hz + (f1_hz - f0_hz) * t / duration_s
    return float(f) if f.ndim == 0 else f


# The closed-loop sweep: the same 1-10 Hz linear sweep, as an ANGLE profile the
# sequence controller tracks. The device's protocol plays motion profiles only
# (no open-loop command playback), so on the rig this is the identification
# experiment; the output-error fit of twin.validation.identify uses the logged command as
# its input, which is as valid in closed loop as in open loop. Velocity
# amplitude 2 rad/s at every frequency (angle 0.32 rad at 1 Hz, 32 mrad at
# 10 Hz): assumption, a level like the open-loop chirp's 2.7 rad/s peak, large
# against the 0.08 rad/s rms of the differentiated encoder, small against the
# 15 rad/s top of the gain table. 0.5 s raised-cosine tapers at both ends start
# and end the table at rest.
SWEEP_VELOCITY_RAD_S = 2.0
SWEEP_TAPER_S = 0.5


def sweep_angle_rad(t_s, duration_s: float = CHIRP_DURATION_S, f0_hz: float = CHIRP_F0_HZ, f1_hz: float = CHIRP_F1_HZ,
                    velocity_rad_s: float = SWEEP_VELOCITY_RAD_S, taper_s: float = SWEEP_TAPER_S):
    """Angle of the closed-loop identification sweep at times t_s (0 outside [0, duration]).

    theta(t) = w(t) * V / (2 pi f(t)) * sin(2 pi (f0 t + (f1 - f0) t^2 / (2 T))),
    f(t) = f0 + (f1 - f0) t / T, w a raised-cosine taper over taper_s at each end.
    """
    if not (duration_s > 2 * taper_s and 0 < f0_hz < f1_hz and velocity_rad_s > 0):
        raise InputError("sweep: need duration > 2 tapers, 0 < f0 < f1 and a positive velocity")
    t = np.asarray(t_s, dtype=float)
    tc = np.clip(t, 0.0, duration_s)
    edge = np.clip(np.minimum(tc, duration_s - tc) / taper_s, 0.0, 1.0)
    taper = 0.5 - 0.5 * np.cos(np.pi * edge)
    # The chirp's own law: its unit-amplitude command is the sine, 0 outside [0, T].
    sine = chirp_command(t, 1.0, f0_hz, f1_hz, duration_s)
    return taper * velocity_rad_s / (2.0 * np.pi * chirp_frequency_hz(t, f0_hz, f1_hz, duration_s)) * sine
