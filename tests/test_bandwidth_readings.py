"""The closed loop's complementary sensitivity under the readings of eq. (16) (twin/rig/bandwidth.py, paper Fig. 9).

The analytic T is checked against computations that do not share its code:
the sampled loop run in time (Runge-Kutta on the continuous plant, the PI line
by line) and the twin's own MuJoCo plant under the PI, each fitted with a sine.
"""

import math

import numpy as np
import pytest

from _tools import load_tool
from twin.errors import InputError
from twin.rig import bandwidth, bandwidth_check, plant, tuning
from twin.rig.controller import CONTROL_RATE_HZ, load_schedule

TS_S = 1.0 / CONTROL_RATE_HZ
CHECK_HZ = np.array([5.0, 20.0, 45.0, 100.0])  # below, at and above T's peak, and Fig. 9's 100 Hz


@pytest.fixture(scope="module")
def top_gains():
    """(Kp, Ki) at the table's highest speed, where the peak of T is largest (the hardest point to match)."""
    table = tuning.design_table(load_schedule())
    return float(table["kp_per_rad"][-1]), float(table["ki_per_rad_s"][-1])


@pytest.mark.parametrize("delay_samples", [0, 1])
def test_the_sampled_loop_run_in_time_has_the_analytic_T(top_gains, delay_samples):
    loop = bandwidth.Loop(bandwidth.eq16().integrated(), TS_S, delay_samples)
    simulated = bandwidth_check.simulate_sine_gain(loop, *top_gains, CHECK_HZ)
    analytic = loop.complementary(*top_gains, CHECK_HZ)
    assert np.max(np.abs(simulated / analytic - 1)) < 1e-3


def test_the_twins_mujoco_loop_has_reading_as_T(top_gains):
    """MuJoCo's <dcmotor> under the PI is reading a (eq. 16, continuous) to a few percent up to 100 Hz."""
    simulated = bandwidth_check.simulate_twin_sine_gain(plant.load_motor(), *top_gains, CHECK_HZ)
    analytic = bandwidth.Loop(bandwidth.eq16().integrated()).complementary(*top_gains, CHECK_HZ)
    assert np.max(np.abs(simulated / analytic - 1)) < 0.05
    assert np.max(np.abs(20 * np.log10(np.abs(simulated / analytic)))) < 0.2  # dB


def test_splitting_eq16_into_motor_and_driver_leaves_T_as_it_was(top_gains):
    motor = plant.load_motor()
    g = bandwidth.eq16()
    m = bandwidth.class_motor(7e-3, motor.resistance_ohm, motor.rotor_inertia_kg_m2, motor.torque_constant_n_m_a)
    split = bandwidth.Loop(g.over(m).times(m).integrated())
    f = np.geomspace(0.1, 2000.0, 500)
    whole = bandwidth.Loop(g.integrated()).complementary(*top_gains, f)
    assert np.max(np.abs(split.complementary(*top_gains, f) / whole - 1)) < 1e-12


def test_bandwidth_peak_and_crossover_of_a_known_loop():
    """kp = 1, ki = 0 on wb/s: L = wb/s, T = 1/(1 + s/wb): -3 dB and 0 dB crossover both at wb, no peak."""
    wb_rad_s = 2 * math.pi * 37.0
    loop = bandwidth.Loop(bandwidth.Plant((wb_rad_s,), (1.0, 0.0)))
    assert bandwidth.bandwidth_hz(loop, 1.0, 0.0) == pytest.approx(37.0, rel=1e-6)
    assert bandwidth.crossover_hz(loop, 1.0, 0.0) == pytest.approx(37.0, rel=1e-6)
    assert bandwidth.peak_db(loop, 1.0, 0.0)[0] == pytest.approx(0.0, abs=1e-6)
    assert bandwidth.phase_margin_deg(loop, 1.0, 0.0) == pytest.approx(90.0, abs=1e-6)


def test_reading_a_is_the_twins_fig9(top_gains):
    """tuning.bandwidth_hz (docs/fig9_complementary.png) takes the first grid point below -3 dB: at most one step high."""
    a = bandwidth.bandwidth_hz(bandwidth.Loop(bandwidth.eq16().integrated()), *top_gains)
    assert a == pytest.approx(tuning.bandwidth_hz(*top_gains), rel=1e-3)
    assert a <= tuning.bandwidth_hz(*top_gains)


def test_the_pi_design_reproduces_pidtunes_documented_example():
    """MathWorks' pidtune(zpk([], [-1 -1 -1], 1), 'PI'): Kp = 1.14, Ki = 0.454 at 0.5205 rad/s, 60 deg."""
    lag_deg = math.degrees(math.atan(0.454 / (1.14 * 0.5205)))
    wc, kp, ki = bandwidth.design_pi(bandwidth.Plant((1.0,), (1.0, 3.0, 3.0, 1.0)), 60.0, lag_deg)
    assert (wc, kp, ki) == pytest.approx((0.5205, 1.14, 0.454), rel=5e-3)
    with pytest.raises(ValueError, match="never reaches"):
        bandwidth.design_pi(bandwidth.eq16().integrated(), 60.0, lag_deg)  # an integrating plant starts at -90 deg


def test_stability_agrees_with_the_peak_and_between_continuous_and_sampled(top_gains):
    continuous = bandwidth.Loop(bandwidth.eq16().integrated())
    sampled = bandwidth.Loop(bandwidth.eq16().integrated(), TS_S, 1)
    assert continuous.is_stable(*top_gains) and sampled.is_stable(*top_gains)
    big = [4.0 * k for k in top_gains]  # past the gain margin (unstable from about x2.7 at this speed)
    assert not continuous.is_stable(*big) and not sampled.is_stable(*big)


def test_a_class_typical_winding_cannot_be_eq16_alone_but_fits_the_sweep_with_a_delay():
    """L = 7 mH makes the motor overdamped (eq. 16 has damping 0.867); a delay takes up the rest within 0.5 %."""
    r_ohm = plant.load_motor().resistance_ohm
    alone = bandwidth.fit_motor(7e-3, r_ohm, with_delay=False)
    delayed = bandwidth.fit_motor(7e-3, r_ohm, with_delay=True)
    assert bandwidth.damping_ratio(alone.motor)[1] > 1.0 > bandwidth.damping_ratio(bandwidth.eq16())[1]
    assert delayed.sweep_error < 5e-3 < alone.sweep_error
    assert 0.5e-3 < delayed.delay_s < 3e-3


def test_the_tool_refuses_a_users_file_before_any_work(tmp_path):
    tool = load_tool("bandwidth_readings")
    mine = tmp_path / "bw.png"
    mine.write_bytes(b"not the project's")
    with pytest.raises(InputError):
        tool.main(["--out", str(mine)])
    assert mine.read_bytes() == b"not the project's"
