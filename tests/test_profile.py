"""The motion profile against a high-accuracy ODE solver and the analytic frequency response."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from twin.sea import profile, ship, waves
from twin.errors import InputError


def reference_solution(axis, excitation, t_eval):
    """Eq. (5) integrated by DOP853 at tight tolerance, written in its second-order form."""
    p = ship.load_ship(axis)
    m_inv, d, c = np.linalg.inv(p.mass_matrix()), p.damping_matrix(), p.stiffness_matrix()

    def rhs(t, y):
        q, v = y[:2], y[2:]
        u = np.array([excitation.force(t), excitation.moment(t)])
        return np.concatenate([v, m_inv @ (u - d @ v - c @ q)])

    sol = solve_ivp(rhs, (0, t_eval[-1]), np.zeros(4), method="DOP853", t_eval=t_eval, rtol=1e-12, atol=1e-13)
    assert sol.success
    return sol.y  # rows: h, theta, h', theta'


@pytest.mark.slow
@pytest.mark.parametrize("axis", ship.AXES)
@pytest.mark.parametrize("wave", profile.PROFILE_KINDS)
def test_table_matches_solve_ivp_to_1e_minus_6_rad(axis, wave):
    prof = profile.model_profile(axis, wave, duration_s=20.0, seed=7)
    regular, irregular = waves.load_waves()
    if wave == "regular":
        ex = waves.regular_excitation(regular)
    else:
        phases = waves.irregular_phases(irregular, np.random.default_rng(7))
        ex = waves.irregular_excitation(irregular, regular, phases)
    y = reference_solution(axis, ex, prof.time_s)
    assert len(prof.time_s) == 2001 and prof.time_s[1] == pytest.approx(0.01)
    assert np.max(np.abs(prof.angle_rad - y[1])) <= 1e-6
    assert np.max(np.abs(prof.rate_rad_s - y[3])) <= 1e-6
    assert np.max(np.abs(prof.heave_m - y[0])) <= 1e-6
    # The acceleration column is the model's theta'' at the same state.
    p = ship.load_ship(axis)
    u = np.stack([ex.force(prof.time_s), ex.moment(prof.time_s)])
    qdd = np.linalg.inv(p.mass_matrix()) @ (u - p.damping_matrix() @ y[2:] - p.stiffness_matrix() @ y[:2])
    assert np.max(np.abs(prof.accel_rad_s2 - qdd[1])) <= 1e-6


@pytest.mark.parametrize("axis", ship.AXES)
def test_regular_steady_state_matches_analytic_frequency_response(axis):
    # After the lightly damped transient has died (tau = 2 M22 / d55 = 112 s for pitch),
    # the response is the sum of eq. (5)'s responses to F = 1e7 sin(t) and P = 5e8 cos(0.9 t).
    prof = profile.model_profile(axis, "regular", duration_s=4000.0)
    t, theta = prof.time_s, prof.angle_rad
    tail = t > 3600.0
    basis = np.stack([np.sin(t), np.cos(t), np.sin(0.9 * t), np.cos(0.9 * t)], axis=1)[tail]
    coef, *_ = np.linalg.lstsq(basis, theta[tail], rcond=None)
    p = ship.load_ship(axis)
    # theta from F: Im(H[1,0] 1e7 e^{jt}) = 1e7 (Re H sin t + Im H cos t); from P: Re(H[1,1] 5e8 e^{j0.9t}).
    h_f = ship.frequency_response(p, 1.0)[1, 0] * 1e7
    h_p = ship.frequency_response(p, 0.9)[1, 1] * 5e8
    expected = np.array([h_f.real, h_f.imag, -h_p.imag, h_p.real])
    np.testing.assert_allclose(coef, expected, rtol=1e-6, atol=1e-9)
    amp_p, phase_p = np.hypot(coef[2], coef[3]), np.arctan2(-coef[2], coef[3])
    assert amp_p == pytest.approx(abs(h_p), rel=1e-6)
    assert phase_p == pytest.approx(np.angle(h_p), abs=1e-6)


def test_same_seed_same_profile_other_seed_other():
    a = profile.model_profile("roll", "irregular", 20.0, seed=3)
    b = profile.model_profile("roll", "irregular", 20.0, seed=3)
    c = profile.model_profile("roll", "irregular", 20.0, seed=4)
    assert np.array_equal(a.angle_rad, b.angle_rad)
    assert a.meta["components"]["phase_rad"] == b.meta["components"]["phase_rad"]
    assert np.max(np.abs(a.angle_rad - c.angle_rad)) > 0.01


@pytest.mark.parametrize("axis", ship.AXES)
def test_irregular_motions_are_the_size_of_the_regular_ones(axis):
    # The default sea state was chosen so (waves.toml); over seeds 0-9 the rms ratio is 1.35.
    reg = np.std(profile.model_profile(axis, "regular", 20.0).angle_rad)
    irr = [np.std(profile.model_profile(axis, "irregular", 20.0, seed=s).angle_rad) for s in range(10)]
    assert 0.7 < np.mean(irr) / reg < 1.6  # measured 1.35 for pitch and roll


def test_user_samples_are_resampled_with_consistent_derivatives():
    rng = np.random.default_rng(42)
    t = np.sort(rng.uniform(0, 10, 400))  # irregular ~40 Hz sampling
    w = 1.3
    prof = profile.from_samples(t, 0.2 * np.sin(w * t), source="test")
    tt = prof.time_s + t[0]
    assert prof.time_s[0] == 0 and prof.meta["time_offset_s"] == pytest.approx(t[0])
    inner = (tt > t[0] + 0.5) & (tt < t[-1] - 0.5)
    np.testing.assert_allclose(prof.angle_rad[inner], 0.2 * np.sin(w * tt[inner]), atol=1e-5)
    np.testing.assert_allclose(prof.rate_rad_s[inner], 0.2 * w * np.cos(w * tt[inner]), atol=1e-3)
    np.testing.assert_allclose(prof.accel_rad_s2[inner], -0.2 * w**2 * np.sin(w * tt[inner]), atol=2e-2)


@pytest.mark.parametrize(
    "t,y,message",
    [
        ([0, 1, 1, 2], [0, 0, 0, 0], "not strictly increasing at data row 3"),
        ([0, 1, np.nan], [0, 0, 0], "non-finite value"),
        ([0, 1, 2], [0, np.inf, 0], "column angle_rad has a non-finite value at data row 2"),
        ([0], [0], "at least 2 samples"),
    ],
)
def test_bad_samples_are_refused(t, y, message):
    with pytest.raises(InputError, match=message):
        profile.from_samples(np.array(t, float), np.array(y, float), source="x.csv")


def test_feasibility_bounds():
    t = np.linspace(0, 2, 201)
    fast = profile.from_samples(t, 16.0 * t, source="fast.csv")
    with pytest.raises(InputError, match="rate reaches 16 rad/s.*15 rad/s"):
        profile.check_feasible(fast, lambda r: np.full_like(r, 1e9), where="fast.csv")
    jerky = profile.from_samples(t, 0.05 * np.sin(2 * np.pi * 10 * t), source="jerky.csv")
    with pytest.raises(InputError, match="acceleration reaches"):
        profile.check_feasible(jerky, lambda r: np.full_like(r, 100.0), where="jerky.csv")
    ok = profile.model_profile("pitch", "regular", 20.0)
    profile.check_feasible(ok, lambda r: np.full_like(r, 100.0))


@pytest.mark.parametrize("duration", [0.0, -1.0, float("nan"), 0.005])
def test_bad_duration(duration):
    with pytest.raises(InputError, match="duration"):
        profile.model_profile("pitch", "regular", duration)


FIELDS = ("time_s", "angle_rad", "rate_rad_s", "accel_rad_s2", "heave_m", "heave_rate_m_s", "heave_accel_m_s2")


@pytest.mark.parametrize("source", [
    profile.model_source("pitch", "irregular", 13.57, 2),
    profile.model_source("roll", "regular", 5.0),
    profile.ZeroSource(profile.table_rows(3.0), {"source": "static"}),
    profile.InMemorySource(profile.from_samples(np.linspace(0, 4, 9), np.sin(np.linspace(0, 4, 9)))),
], ids=["irregular", "regular", "zeros", "in-memory"])
def test_table_rows_in_any_pieces_are_the_whole_table(source):
    """What a streamed run relies on: a row is a function of its index alone, so pieces concatenate
    to the whole table bit for bit (and the model's whole table is model_profile's)."""
    whole = source.whole()
    assert len(whole.time_s) == source.n_rows and source.duration_s == pytest.approx(whole.duration_s, abs=1e-12)
    cuts = [0, 1, 2, 300, 301, 999, source.n_rows + 5]
    pieces = [source.rows(a, b - a) for a, b in zip(cuts, cuts[1:])]
    for f in FIELDS:
        if getattr(whole, f) is not None:
            assert np.array_equal(np.concatenate([getattr(p, f) for p in pieces]), getattr(whole, f)), f
    assert len(source.rows(source.n_rows + 10, 5).time_s) == 0
    if isinstance(source, profile.ModelSource):
        meta = source.meta
        ref = profile.model_profile(meta["axis"], meta["wave"], source.duration_s, meta.get("seed", 0))
        for f in FIELDS:
            assert np.array_equal(getattr(ref, f), getattr(whole, f)), f
