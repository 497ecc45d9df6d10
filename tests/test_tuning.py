"""The gain table (assets/params/gains.toml, Fig. 8): current with its design, and each point what it was designed to be.

Checked independently of twin/rig/tuning.py's closed form: the loop's
crossover is found by root-finding on |L(jw)| = 1 with the plant written
here from eq. (16)'s coefficients, and stability from the closed loop's
characteristic polynomial.
"""

import tomllib

import numpy as np
from scipy.optimize import brentq

from _tools import load_tool
from twin.params import default_path
from twin.rig import tuning
from twin.rig.controller import load_controller, load_schedule

B0, A1, A0 = 1.1975e6, 576.4353, 1.1053e5  # eq. (16): G(s) = B0 / (s^2 + A1 s + A0), command -> rad/s


def _tune_gains():
    return load_tool("tune_gains")


def test_shipped_table_is_what_its_design_gives():
    schedule = load_schedule()
    text = _tune_gains().gains_toml(schedule, tuning.design_table(schedule))
    assert default_path("gains").read_text() == text, "gains.toml is stale: run python tools/tune_gains.py"


def loop_gain(kp, ki, w):
    s = 1j * w
    return (kp + ki / s) * B0 / (s * s + A1 * s + A0) / s  # PI on G(s)/s: command -> angle


def test_every_point_has_its_designed_margin_and_a_stable_loop():
    schedule = load_schedule()
    gains = tomllib.loads(default_path("gains").read_text())
    speeds = np.array(gains["speeds_rad_s"])
    assert len(speeds) == schedule.points and np.allclose(speeds[[0, -1]], [schedule.speed_min_rad_s, schedule.speed_max_rad_s])
    f = np.log(speeds / speeds[0]) / np.log(speeds[-1] / speeds[0])
    pm_designed = schedule.pm_low_deg + (schedule.pm_high_deg - schedule.pm_low_deg) * f
    for kp, ki, pm in zip(gains["kp_per_rad"], gains["ki_per_rad_s"], pm_designed):
        wc = brentq(lambda w: abs(loop_gain(kp, ki, w)) - 1.0, 1.0, 1e5)
        # L(jw) = |L| e^(j phase): the phase of the PI (-90..0), of 1/s (-90) and of G (0..-180): unwrap from -90.
        phase_deg = -90.0 + np.degrees(np.angle(kp + ki / (1j * wc))) + np.degrees(np.angle(B0 / ((1j * wc) ** 2 + A1 * 1j * wc + A0)))
        assert abs(180.0 + phase_deg - pm) < 0.01, (kp, ki, pm)
        # Closed loop s^2 (s^2 + A1 s + A0) + B0 (kp s + ki) = 0: all four poles in the left half-plane.
        poles = np.roots([1.0, A1, A0, B0 * kp, B0 * ki])
        assert np.all(poles.real < 0)


def test_controller_loads_the_table():
    p = load_controller()
    assert len(p.speeds_rad_s) == len(p.kp_per_rad) == len(p.ki_per_rad_s) == load_schedule().points
