"""The IMU's recursive filters (twin/sensor/iir.py, twin/sensor/_iir.c) against scipy.signal, and the
closed-form Butterworth (twin/sensor/imu.py) against scipy's design and exact arithmetic.

scipy.signal is the independent implementation here: the compiled filters
must give its bits, and the model with them the counts and floats that the
scipy path (the reference the twin used before) gives.
"""

from __future__ import annotations

import dataclasses
from fractions import Fraction

import numpy as np
import pytest
from scipy import signal

from twin.sensor import imu, iir, imu_config

RATE_HZ = 10000.0
CUTOFFS_HZ = (5.0, 10.0, 20.833333333333332, 100.0, 250.0, 1000.0, 2500.0, 4900.0)


@pytest.fixture(params=[True, False], ids=["compiled", "scipy-fallback"])
def path(request, monkeypatch):
    """Run a test on the compiled filters and again on the fallback used without a C compiler."""
    if request.param:
        if not iir.compiled():
            pytest.skip("no C compiler here")
    else:
        monkeypatch.setattr(iir, "_lib", False)
    return request.param


@pytest.mark.parametrize("cutoff_hz", CUTOFFS_HZ)
def test_closed_form_butterworth_is_scipys_design(cutoff_hz):
    ours = imu.lowpass_sos(cutoff_hz, RATE_HZ)
    theirs = signal.butter(2, cutoff_hz, btype="low", fs=RATE_HZ, output="sos")
    # a1 = 2 (k^2 - 1) / (1 + sqrt(2) k + k^2) passes through 0 at fs / 4: an absolute floor there.
    np.testing.assert_allclose(ours, theirs, rtol=2e-15, atol=4e-16)


@pytest.mark.parametrize("cutoff_hz", CUTOFFS_HZ)
def test_response_is_minus_3_db_at_the_cutoff_and_one_at_dc(cutoff_hz):
    """To the coefficients' rounding: 1 + a1 + a2 = 4 k^2 / (1 + sqrt(2) k + k^2) is
    small at a low cutoff, so eps in a1 moves the DC gain by about eps / k^2
    (1e-11 at 5 Hz; scipy's own design: 2e-12)."""
    k = np.tan(np.pi * cutoff_hz / RATE_HZ)
    h = imu.lowpass_response(np.array([0.0, cutoff_hz]), cutoff_hz, RATE_HZ)
    assert abs(abs(h[0]) - 1.0) < 1e-15 / k**2 + 1e-14
    assert abs(abs(h[1]) - 2 ** -0.5) < 1e-15 / k**2 + 1e-14


@pytest.mark.parametrize("cutoff_hz", CUTOFFS_HZ)
def test_steady_state_is_exact(cutoff_hz):
    """The closed form against exact rational arithmetic on the same coefficients
    (scipy's sosfilt_zi solves a linear system, off by 4e-12 at 10 Hz)."""
    sos = imu.lowpass_sos(cutoff_hz, RATE_HZ)
    b0, b1, b2, a0, a1, a2 = (Fraction(float(v)) for v in sos[0])
    y = (b0 + b1 + b2) / (a0 + a1 + a2)
    exact = np.array([float(y - b0), float(b2 - a2 * y)])
    np.testing.assert_allclose(iir.steady_state(sos)[0], exact, rtol=0, atol=2.3e-16)
    np.testing.assert_allclose(iir.steady_state(sos), signal.sosfilt_zi(sos), rtol=0, atol=1e-11)


def test_a_filter_at_rest_stays_at_rest():
    sos = imu.lowpass_sos(20.833333333333332, RATE_HZ)
    x = np.full((1000, 3), [0.3, -9.80665, 2.0])
    zi = iir.steady_state(sos)[None, :, :] * x[0][:, None, None]
    y, _ = iir.sosfilt(sos, x, zi)
    np.testing.assert_allclose(y, x, rtol=1e-11)  # the DC gain's rounding, 7e-13 at this cutoff


def test_sosfilt_gives_scipys_bits_across_chunks(path):
    rng = np.random.default_rng(20261217)
    x = rng.standard_normal((30001, 3)) * [1.0, 10.0, 1e-3]
    sos = np.vstack([imu.lowpass_sos(100.0, RATE_HZ), imu.lowpass_sos(700.0, RATE_HZ)])  # two sections
    zi0 = rng.standard_normal((3, 2, 2))
    want, want_zf = signal.sosfilt(sos, x, axis=0, zi=zi0.transpose(1, 2, 0))
    pieces, zi = [], zi0
    for lo, hi in ((0, 1), (1, 9999), (9999, 20000), (20000, 30001)):
        y, zi = iir.sosfilt(sos, x[lo:hi], zi)
        pieces.append(y)
    assert np.array_equal(np.concatenate(pieces), want)
    assert np.array_equal(zi, want_zf.transpose(2, 0, 1))


def test_sosfilt_leaves_its_inputs_alone(path):
    x = np.arange(30.0).reshape(10, 3)
    zi = np.ones((3, 1, 2))
    iir.sosfilt(imu.lowpass_sos(100.0, RATE_HZ), x, zi)
    assert np.array_equal(x, np.arange(30.0).reshape(10, 3)) and np.all(zi == 1.0)


def test_first_order_gives_lfilters_bits_and_chains_across_chunks(path):
    rng = np.random.default_rng(7)
    m = 5000
    phi = np.array([0.999, 0.9, 1.0, 0.5, 1.0 - 1e-9, 0.0])
    first = rng.standard_normal(6)
    e = rng.standard_normal((6, 2 * m))
    out, nxt = iir.first_order(phi, first, e[:, :m])
    out2, nxt2 = iir.first_order(phi, nxt, e[:, m:])
    for i in range(6):
        want = signal.lfilter([1.0], [1.0, -phi[i]], np.concatenate(([first[i]], e[i, :-1])))
        assert np.array_equal(np.concatenate([out[i], out2[i]]), want), i
        assert nxt2[i] == e[i, -1] + phi[i] * want[-1]


def test_bad_shapes_are_refused():
    sos = imu.lowpass_sos(100.0, RATE_HZ)
    with pytest.raises(ValueError, match="zi must be"):
        iir.sosfilt(sos, np.zeros((4, 3)), np.zeros((2, 1, 2)))
    with pytest.raises(ValueError, match="a0 == 1"):
        iir.sosfilt(sos * 2, np.zeros((4, 3)), np.zeros((3, 1, 2)))
    with pytest.raises(ValueError, match="at least one sample"):
        iir.first_order(np.ones(2), np.zeros(2), np.zeros((2, 0)))


def _reference_path(monkeypatch):
    """The IMU model on scipy.signal's design, steady state and filters (the path before twin/sensor/_iir.c)."""
    monkeypatch.setattr(imu, "lowpass_sos", lambda fc, fs: signal.butter(imu.LOWPASS_ORDER, fc, fs=fs, output="sos"))
    monkeypatch.setattr(iir, "steady_state", signal.sosfilt_zi)
    monkeypatch.setattr(iir, "_lib", False)


def test_imu_counts_identical_and_floats_within_1e_12_of_the_scipy_path(monkeypatch):
    """A 3 s swinging input, shipped error model, fixed seed, fed in uneven chunks."""
    params = dataclasses.replace(imu_config.load_imu(), quantization_enabled=False)
    t = np.arange(30000) / RATE_HZ
    w = np.stack([0.8 * np.sin(2 * np.pi * 0.3 * t), 1.5 * np.sin(2 * np.pi * 1.1 * t), 0.1 * np.cos(t)], axis=1)
    f = np.stack([2.0 * np.cos(2 * np.pi * 0.3 * t), 0.5 * np.sin(3 * t), 9.80665 + 0.2 * np.sin(5 * t)], axis=1)

    def samples(quantised: bool):
        p = dataclasses.replace(params, quantization_enabled=quantised)
        model = imu.Max21100(p, np.random.default_rng(42), RATE_HZ)
        cuts = (0, 7, 10000, 10001, 23456, 30000)
        return imu.ImuSamples.concatenate([model.process(t[a:b], w[a:b], f[a:b]) for a, b in zip(cuts, cuts[1:])])

    ours = {q: samples(q) for q in (True, False)}
    with monkeypatch.context() as m:
        _reference_path(m)
        ref = {q: samples(q) for q in (True, False)}
    assert np.array_equal(ours[True].raw, ref[True].raw)
    assert np.array_equal(ours[True].gyro_rad_s, ref[True].gyro_rad_s)
    assert np.array_equal(ours[True].gyro_bias_rad_s, ref[True].gyro_bias_rad_s)
    for name in ("gyro_rad_s", "accel_m_s2"):  # unquantised: the filter's own floats
        a, b = getattr(ours[False], name), getattr(ref[False], name)
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12 * np.max(np.abs(b)))
