"""The IMU's biases, scale factors and misalignment from static poses (numerics only, no I/O).

The experiment: the rig holds the rotor at several angles about the hinge (a
staircase: hold, move, hold, ...; assets/profiles/static_poses.csv, made by
:func:`static_pose_profile`), and sweeps at constant rate between some of
them. The command is python -m twin.calibrate --static-poses RUN.

Model (twin/sensor/imu.py's, in the sensor frame S):

    f = A_a f_S + b_a,          A_a = (I + diag(s_a)) (I + M_a)
    w = A_g w_S + G f_S + b_g,  A_g = (I + diag(s_g)) (I + M_g)

At rest the specific force is f_S = R_RS(q)^T (-g_R): gravity seen from the
sensor at hinge angle q. R_RS(q) = Rot(n, q) R0 comes from the MuJoCo model's
own rigid-body kinematics at q = 0 (twin.sensor.groundtruth.hinge_frame: hinge axis n,
site orientation R0) and g_R is the model's gravity; the encoder angle is the
truth for q. Nothing here goes through the IMU model's code.

What one axis can see. The rig turns about one axis only, the hinge, which is
S's y for the pitch mount and S's x for the roll mount (index h below; the
model's kinematics say which). Gravity then sweeps the plane of the other two
axes and f_S has no component along h (the hinge is horizontal), so every
coefficient that multiplies the h component is invisible:

- accelerometer: the biases b_a (all three), the scale factors s_a of the two
  in-plane axes, and the misalignment M_a[i][j] for every column j != h
  (pitch: xz, yx, yz, zx; roll: xy, xz, yz, zy). Not seen: s_a[h] and the two
  M_a[i][h] (pitch: xy, zy; roll: yx, zx), kept at their base values.
- gyroscope, from the holds: the biases b_g (all three; the mean rate while
  static), and the g-sensitivity G[i][j] for j != h. Earth's rate (7.3e-5
  rad/s at most, its projection on S changing with the pose) is read as part
  of the bias: it is 120 times below the turn-on bias spread (8.7e-3 rad/s,
  assets/params/imu.toml) and near the bias instability (5e-5 rad/s), so it
  is not modelled.
- gyroscope, from constant-rate sweeps (when the run has them): w_S = omega
  n_S, so the column h of A_g: the hinge axis's scale factor s_g[h] and the
  misalignment M_g[i][h] of the two other axes (pitch: xy, zy; roll: yx, zx),
  with the encoder's mean rate (angle change over time) as truth. The other
  gyro scale factors and misalignments need rotation about other axes: base.

An encoder zero offset cannot be told from a rotation of the board about the
hinge: it is fitted into the antisymmetric part of the accelerometer's
in-plane misalignment pair (pitch: xz and zx), which is what the twin needs to
reproduce the readings against the encoder.

Each row of A (with its bias, and for the gyro the columns of G) is one linear
least-squares problem over the segment means; the exact inversion
s_i = A_ii - 1, M_ij = A_ij / A_ii needs no small-angle approximation. The
standard errors are residual based: sigma^2 = RSS / (n - p) times
(X^T X)^-1, mapped to s and M to first order. Each row also has a linear
drift term (bias change over the run), and the biases are those at the
middle of the holds. Of the errors: the white noise of a 2 s mean (8e-5 rad/s
for the gyro, 1e-3 m/s^2 for the accelerometer at imu.toml's densities) and
the bias instability limit the g-sensitivity to a few 1e-6 (rad/s)/(m/s^2)
with the shipped profile; the residual errors do not see the instability's
time correlation, so they can read low by a factor of about 2.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from twin.errors import InputError
from twin.sensor.groundtruth import hinge_quat_wxyz
from twin.sensor.imu import misalignment_matrix
from twin.sensor.imu_config import MISALIGNMENT_ENTRIES, ImuParams
from twin.sensor.rotation import quat_to_mat

# ---- the shipped pose profile ------------------------------------------------------
# assumption: 30 deg steps give 12 poses over the full turn (gravity seen at
# 12 directions in the sensor's plane: 4 unknowns per accelerometer row, 8
# degrees of freedom left for the residual-based errors).
POSE_STEP_RAD = np.deg2rad(30.0)
POSE_FIRST_RAD = np.deg2rad(-165.0)  # -165 .. +165 deg: symmetric, no pose on the +-180 deg seam
POSES = 12
# assumption: 2.5 s per hold: the mean of 1 kHz samples over the 2 s left after
# settling has 1.5e-3 / sqrt(2) = 1.1e-3 m/s^2 of white noise (imu.toml's
# density), 1e-4 g; the first hold is longer because the logger starts with it.
HOLD_S = 2.5
FIRST_HOLD_S = 3.0
# assumption: 0.5 s minimum-jerk moves of 30 deg: peak 12 rad/s^2, far inside
# the motor's 4500 rad/s^2 (twin.rig.plant.max_accel_rad_s2) and the 15 rad/s gain table.
MOVE_S = 0.5
# Two sweeps over 330 deg, down then up, at 2 rad/s (46 % of the 250 dps range,
# so the scale factor is seen on a large rate without saturating), with 0.5 s
# smooth rate ramps: about 2.4 s at constant rate each.
SWEEP_RATE_RAD_S = 2.0
SWEEP_RAMP_S = 0.5
PROFILE_SAMPLE_S = 0.02  # the CSV's rows; twin.run resamples it to the 10 ms table by a cubic spline

# ---- segment detection ----------------------------------------------------------
# The encoder's rate: the least-squares slope over a 0.1 s window. Its noise
# for N samples over T s of readings with rms noise s is s sqrt(12 / N) / T:
# at 1 kHz, 1.9 mrad/s for the AS5048A's 0.5 mrad (encoder.toml) and 3.8 mrad/s
# at its 1.047 mrad datasheet bound. A difference of the window's end readings
# would have sqrt(2) s / T, 7-15 mrad/s, too close to HOLD_RATE_RAD_S.
RATE_WINDOW_S = 0.1
# Static: |rate| below 0.02 rad/s (5 counts per second, above the quantisation).
HOLD_RATE_RAD_S = 0.02
# assumption: the controller and the accelerometer's 20.8 Hz low-pass settle
# within 0.2 s after a move (the Butterworth's step settles in ~30 ms).
HOLD_SETTLE_S = 0.2
HOLD_END_MARGIN_S = 0.05
MIN_HOLD_S = 1.0  # after trimming: 1000 samples at 1 kHz per mean
# A sweep: |rate| above 0.5 rad/s and within 2 % of its median for at least 1 s
# (the 10 ms table's steps ripple the 0.1 s rate by well under that).
MIN_SWEEP_RATE_RAD_S = 0.5
SWEEP_RATE_TOLERANCE = 0.02
SWEEP_MARGIN_S = 0.1
MIN_SWEEP_S = 1.0
MIN_POSES = 6  # 3 unknowns per accelerometer row (bias, 2 in-plane coefficients), 3 left for the errors
MAX_CONDITION = 1e3  # the design matrix's condition number: poses too close together above this


def _min_jerk(u: np.ndarray) -> np.ndarray:
    return u**3 * (10.0 - 15.0 * u + 6.0 * u**2)


def static_pose_profile() -> tuple[np.ndarray, np.ndarray]:
    """The shipped pose profile (assets/profiles/static_poses.csv): time_s, angle_rad.

    12 holds 30 deg apart from -165 to +165 deg with 0.5 s minimum-jerk moves,
    then a constant-rate sweep down to -165 deg, a hold, a sweep back up to
    +165 deg and a last hold (14 holds, 2 sweeps, about 48 s).
    """
    pieces_t: list[np.ndarray] = []
    pieces_q: list[np.ndarray] = []
    t0 = 0.0

    def add(duration_s: float, angle_of_u) -> None:
        nonlocal t0
        n = round(duration_s / PROFILE_SAMPLE_S)
        u = np.arange(n) / n
        pieces_t.append(t0 + u * duration_s)
        pieces_q.append(angle_of_u(u))
        t0 += duration_s

    def hold(angle: float, duration_s: float) -> None:
        add(duration_s, lambda u: np.full_like(u, angle))

    def move(a: float, b: float) -> None:
        add(MOVE_S, lambda u: a + (b - a) * _min_jerk(u))

    def sweep(a: float, b: float) -> None:
        # Rate w * smoothstep(u) up over the ramp, w constant, then down: each ramp covers w * ramp / 2.
        w = np.sign(b - a) * SWEEP_RATE_RAD_S
        cruise_s = (abs(b - a) - SWEEP_RATE_RAD_S * SWEEP_RAMP_S) / SWEEP_RATE_RAD_S
        add(SWEEP_RAMP_S, lambda u: a + w * SWEEP_RAMP_S * (u**3 - u**4 / 2))
        a1 = a + w * SWEEP_RAMP_S / 2
        add(cruise_s, lambda u: a1 + w * cruise_s * u)
        a2 = a1 + w * cruise_s
        add(SWEEP_RAMP_S, lambda u: a2 + w * SWEEP_RAMP_S * (u - u**3 + u**4 / 2))

    poses = POSE_FIRST_RAD + POSE_STEP_RAD * np.arange(POSES)
    hold(poses[0], FIRST_HOLD_S)
    for a, b in zip(poses[:-1], poses[1:]):
        move(a, b)
        hold(b, HOLD_S)
    sweep(poses[-1], poses[0])
    hold(poses[0], HOLD_S)
    sweep(poses[0], poses[-1])
    hold(poses[-1], HOLD_S)
    t = np.concatenate(pieces_t + [[t0]])
    q = np.concatenate(pieces_q + [[poses[-1]]])
    return np.round(t, 9), q


# ---- segments ----------------------------------------------------------------------

@dataclasses.dataclass(frozen=True)
class Segment:
    """A stretch of a run used by the fit: a hold or a constant-rate sweep.

    Attributes
    ----------
    start_s, end_s : float
        The stretch on the run's clock (trimmed of the settling).
    angle_rad : float
        Mean encoder angle (a hold's pose).
    rate_rad_s : float
        Encoder angle change over the stretch's time (0 for a hold, nearly).
    samples : int
        IMU samples averaged.
    gyro_rad_s, accel_m_s2 : array (3,)
        The IMU's means over the stretch.
    specific_force_S_m_s2 : array (3,)
        The nominal specific force in S from the kinematics (mean over the samples).
    """

    start_s: float
    end_s: float
    angle_rad: float
    rate_rad_s: float
    samples: int
    gyro_rad_s: np.ndarray
    accel_m_s2: np.ndarray
    specific_force_S_m_s2: np.ndarray


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """(first, last + 1) of each run of True."""
    d = np.diff(np.concatenate(([0], mask.astype(np.int8), [0])))
    return list(zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1)))


def window_slope(t: np.ndarray, q: np.ndarray, window_s: float) -> np.ndarray:
    """Least-squares slope of q(t) over +-window_s / 2 about each sample, on the
    samples' own times (NaN where the window holds fewer than two times)."""
    lo = np.searchsorted(t, t - window_s / 2)
    hi = np.searchsorted(t, t + window_s / 2, side="right")  # exclusive
    tc, qc = t - t[0], q - q[0]  # centred for the running sums' precision

    def window_sum(x):
        c = np.concatenate(([0.0], np.cumsum(x)))
        return c[hi] - c[lo]

    n = (hi - lo).astype(float)
    st, sq = window_sum(tc), window_sum(qc)
    sxx = window_sum(tc * tc) - st * st / n
    sxy = window_sum(tc * qc) - st * sq / n
    ok = (n >= 2) & (sxx > 1e-12 * window_s**2 * n)
    return np.where(ok, sxy / np.where(ok, sxx, 1.0), np.nan)


def find_segments(time_s: np.ndarray, encoder_rad: np.ndarray) -> tuple[list[tuple[float, float]], list[tuple[float, float]]]:
    """The holds and the constant-rate sweeps of a run, from its encoder angle.

    Parameters
    ----------
    time_s, encoder_rad : array (N,)
        trace.csv's time and encoder angle (any wrapping; non-finite rows are dropped).

    Returns
    -------
    holds, sweeps : list of (start_s, end_s)
        Trimmed stretches, each at least MIN_HOLD_S / MIN_SWEEP_S long.
    """
    t = np.asarray(time_s, dtype=float)
    q = np.asarray(encoder_rad, dtype=float)
    ok = np.isfinite(t) & np.isfinite(q)
    t, q = t[ok], np.unwrap(q[ok])
    if len(t) < 3:
        return [], []
    rate = window_slope(t, q, RATE_WINDOW_S)
    holds = []
    for a, b in _runs(np.abs(rate) < HOLD_RATE_RAD_S):
        s, e = t[a] + HOLD_SETTLE_S, t[b - 1] - HOLD_END_MARGIN_S
        if e - s >= MIN_HOLD_S:
            holds.append((float(s), float(e)))
    sweeps = []
    for a, b in _runs(np.abs(rate) > MIN_SWEEP_RATE_RAD_S):
        med = np.median(rate[a:b])
        for c, d in _runs(np.abs(rate[a:b] - med) <= SWEEP_RATE_TOLERANCE * abs(med)):
            s, e = t[a + c] + SWEEP_MARGIN_S, t[a + d - 1] - SWEEP_MARGIN_S
            if e - s >= MIN_SWEEP_S:
                sweeps.append((float(s), float(e)))
    return holds, sweeps


def specific_force_at_rest(frame: dict[str, np.ndarray], gravity_R_m_s2: np.ndarray, angle_rad: np.ndarray) -> np.ndarray:
    """f_S = R_RS(q)^T (-g_R) (M, 3): what an ideal accelerometer reads at rest at hinge angles q."""
    r_rs = quat_to_mat(hinge_quat_wxyz(frame, np.atleast_1d(np.asarray(angle_rad, dtype=float))))
    return np.einsum("mji,j->mi", r_rs, -np.asarray(gravity_R_m_s2, dtype=float))


def hinge_axis_in_sensor(frame: dict[str, np.ndarray]) -> tuple[int, np.ndarray]:
    """The index h of the sensor axis on the hinge, and the hinge axis n_S in S."""
    n = frame["axis"] / np.linalg.norm(frame["axis"])
    n_s = frame["R0"].T @ n
    h = int(np.argmax(np.abs(n_s)))
    if abs(n_s[h]) < 0.999:  # 2.6 deg: the identifiability split below assumes a sensor axis on the hinge
        raise InputError(f"the mount puts no IMU axis on the hinge (hinge in S: {np.round(n_s, 4).tolist()}); "
                         "the static-pose fit needs one")
    return h, n_s


def segment_means(stretches, trace_t: np.ndarray, encoder_rad: np.ndarray, imu_t: np.ndarray, gyro: np.ndarray,
                  accel: np.ndarray, frame: dict[str, np.ndarray], gravity_R_m_s2: np.ndarray) -> list[Segment]:
    """The IMU means, encoder angle and rate, and the nominal specific force of each stretch."""
    ok = np.isfinite(trace_t) & np.isfinite(encoder_rad)
    tt, qq = trace_t[ok], np.unwrap(encoder_rad[ok])
    _, n_s = hinge_axis_in_sensor(frame)
    # The lever arm from the hinge to the site in S, its part across the axis (centripetal at constant rate).
    lever_s = frame["R0"].T @ (frame["p0"] - frame["anchor"])
    lever_perp_s = lever_s - n_s * (n_s @ lever_s)
    out = []
    for s, e in stretches:
        inside = (imu_t >= s) & (imu_t <= e)
        if inside.sum() < 2:
            continue
        q_imu = np.interp(imu_t[inside], tt, qq)
        q_s, q_e = np.interp([s, e], tt, qq)
        rate = (q_e - q_s) / (e - s)
        f_s = specific_force_at_rest(frame, gravity_R_m_s2, q_imu).mean(axis=0) - rate**2 * lever_perp_s
        out.append(Segment(start_s=s, end_s=e, angle_rad=float(np.mean(q_imu)), rate_rad_s=float(rate),
                           samples=int(inside.sum()), gyro_rad_s=gyro[inside].mean(axis=0),
                           accel_m_s2=accel[inside].mean(axis=0), specific_force_S_m_s2=f_s))
    return out


# ---- the fit ---------------------------------------------------------------------

@dataclasses.dataclass(frozen=True)
class Estimate:
    """One fitted parameter vector, in the units and order of its imu.toml key.

    Attributes
    ----------
    value : array
        The fit where identified, the base value elsewhere.
    std_error : array
        Residual-based standard error (NaN where not identified).
    identified : array of bool
        Which entries the experiment sees.
    """

    value: np.ndarray
    std_error: np.ndarray
    identified: np.ndarray

    def as_dict(self) -> dict:
        return {"value": self.value.tolist(), "std_error": [None if not np.isfinite(v) else float(v) for v in self.std_error],
                "identified": self.identified.tolist()}


@dataclasses.dataclass(frozen=True)
class StaticPoseFit:
    """The static-pose fit: one Estimate per imu.toml fixed key, and what it was fitted on.

    Attributes
    ----------
    estimates : dict of str to Estimate
        Keyed by the ImuParams field it fills (twin.sensor.imu.FIXED_ERROR_LENGTHS).
    hinge_axis : str
        'x', 'y' or 'z': the sensor axis on the hinge.
    holds, sweeps : list of Segment
        The stretches used.
    accel_residual_rms_m_s2, gyro_residual_rms_rad_s : float
        RMS of the fits' residuals over the segment means.
    """

    estimates: dict[str, Estimate]
    hinge_axis: str
    holds: list[Segment]
    sweeps: list[Segment]
    accel_residual_rms_m_s2: float
    gyro_residual_rms_rad_s: float


def _lstsq(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """beta, its standard errors (residual based), residuals."""
    beta, *_ = np.linalg.lstsq(x, y, rcond=None)
    res = y - x @ beta
    dof = len(y) - x.shape[1]
    if dof > 0:
        cov = (res @ res / dof) * np.linalg.inv(x.T @ x)
        se = np.sqrt(np.diag(cov))
    else:
        se = np.full(x.shape[1], np.nan)
    return beta, se, res


def _base(params: ImuParams) -> dict[str, np.ndarray]:
    """The base file's fixed values, or the draws' mean (0) where it has none."""
    out = {}
    for key, n in (("gyro_turn_on_bias_rad_s", 3), ("accel_turn_on_bias_m_s2", 3), ("gyro_scale_factor_pct", 3),
                   ("accel_scale_factor_pct", 3), ("gyro_misalignment_rad", 6), ("accel_misalignment_rad", 6),
                   ("gyro_g_sensitivity_rad_s_per_m_s2_rows", 9)):
        v = getattr(params, key)
        out[key] = np.zeros(n) if v is None else np.array(v, dtype=float)
    return out


def _matrix_estimates(a: np.ndarray, a_se: np.ndarray, seen: np.ndarray, base_sf_pct: np.ndarray,
                      base_mis: np.ndarray) -> tuple[Estimate, Estimate]:
    """Scale factor (pct) and misalignment (6) from A = (I + diag s)(I + M), where seen[i, j] says A[i, j] was fitted."""
    sf = base_sf_pct / 100.0
    sf_se = np.full(3, np.nan)
    sf_seen = np.diag(seen).copy()
    for i in range(3):
        if sf_seen[i]:
            sf[i], sf_se[i] = a[i, i] - 1.0, a_se[i, i]
    m_base = misalignment_matrix(base_mis)
    mis, mis_se, mis_seen = np.empty(6), np.full(6, np.nan), np.zeros(6, bool)
    for k, (i, j) in enumerate(MISALIGNMENT_ENTRIES):
        if seen[i, j]:
            mis[k], mis_se[k], mis_seen[k] = a[i, j] / (1.0 + sf[i]), a_se[i, j] / (1.0 + sf[i]), True
        else:
            mis[k] = m_base[i, j]
    return Estimate(100.0 * sf, 100.0 * sf_se, sf_seen), Estimate(mis, mis_se, mis_seen)


def fit_static_poses(trace_t: np.ndarray, encoder_rad: np.ndarray, imu_t: np.ndarray, gyro_rad_s: np.ndarray,
                     accel_m_s2: np.ndarray, frame: dict[str, np.ndarray], gravity_R_m_s2: np.ndarray,
                     base: ImuParams, where: str = "run") -> StaticPoseFit:
    """Fit the identifiable constant errors of the IMU to a static-pose run.

    Parameters
    ----------
    trace_t, encoder_rad : array (N,)
        trace.csv's time and encoder angle (the truth for the hinge angle).
    imu_t : array (M,)
        IMU sample times on the same clock.
    gyro_rad_s, accel_m_s2 : array (M, 3)
        The IMU's samples in S.
    frame : dict
        twin.sensor.groundtruth.hinge_frame of the nominal model (axis, anchor, p0, R0).
    gravity_R_m_s2 : array (3,)
        The model's gravity in the world frame.
    base : ImuParams
        Supplies the values of what the experiment cannot see.
    where : str
        What to name in an error message.

    Returns
    -------
    StaticPoseFit

    Raises
    ------
    InputError
        Fewer than MIN_POSES holds, or poses too close together to separate
        the unknowns.
    """
    trace_t, encoder_rad = np.asarray(trace_t, float), np.asarray(encoder_rad, float)
    imu_t = np.asarray(imu_t, float)
    gyro, accel = np.asarray(gyro_rad_s, float), np.asarray(accel_m_s2, float)
    if not np.isfinite(encoder_rad).any():
        raise InputError(f"{where}: no encoder angle in trace.csv to find the static poses by")
    h, n_s = hinge_axis_in_sensor(frame)
    hold_spans, sweep_spans = find_segments(trace_t, encoder_rad)
    holds = segment_means(hold_spans, trace_t, encoder_rad, imu_t, gyro, accel, frame, gravity_R_m_s2)
    sweeps = segment_means(sweep_spans, trace_t, encoder_rad, imu_t, gyro, accel, frame, gravity_R_m_s2)
    if len(holds) < MIN_POSES:
        raise InputError(f"{where}: found {len(holds)} static hold(s) of at least {MIN_HOLD_S:g} s (encoder rate below "
                         f"{HOLD_RATE_RAD_S:g} rad/s), the static-pose fit needs {MIN_POSES} or more: run "
                         "assets/profiles/static_poses.csv")
    b0 = _base(base)
    cols = [j for j in range(3) if j != h]
    f_hold = np.array([s.specific_force_S_m_s2 for s in holds])
    # A linear bias drift over the run is a regressor too (its slope is not reported): the
    # staircase visits the poses in angle order, so a drift left out (a real sensor's warm-up;
    # the model's bias instability, ~5e-5 rad/s over 50 s) would be read as scale factor,
    # misalignment or g-sensitivity. The bias reported is the one at the middle of the holds.
    t_mid = 0.5 * (holds[0].start_s + holds[-1].end_s)
    drift_hold = np.array([0.5 * (s.start_s + s.end_s) for s in holds]) - t_mid
    x_hold = np.column_stack([np.ones(len(holds)), f_hold[:, cols], drift_hold])
    cond = np.linalg.cond(x_hold)
    if not cond < MAX_CONDITION:
        raise InputError(f"{where}: the {len(holds)} static poses are too close together to separate bias, scale and "
                         f"misalignment (condition number {cond:.3g}); spread them over the full turn")

    # Accelerometer, one row at a time: y = b_i + sum_{j != h} A_ij f_j (+ the base A_ih f_h, nearly 0).
    sf_base, mis_base = b0["accel_scale_factor_pct"] / 100.0, misalignment_matrix(b0["accel_misalignment_rad"])
    a_base = (1.0 + sf_base)[:, None] * (np.eye(3) + mis_base)
    a, a_se, seen = a_base.copy(), np.full((3, 3), np.nan), np.zeros((3, 3), bool)
    bias, bias_se = np.empty(3), np.empty(3)
    acc_res = []
    for i in range(3):
        y = np.array([s.accel_m_s2[i] for s in holds]) - a_base[i, h] * f_hold[:, h]
        beta, se, res = _lstsq(x_hold, y)
        bias[i], bias_se[i] = beta[0], se[0]
        a[i, cols], a_se[i, cols], seen[i, cols] = beta[1:3], se[1:3], True
        acc_res.append(res)
    accel_sf, accel_mis = _matrix_estimates(a, a_se, seen, b0["accel_scale_factor_pct"], b0["accel_misalignment_rad"])
    est = {"accel_turn_on_bias_m_s2": Estimate(bias, bias_se, np.ones(3, bool)),
           "accel_scale_factor_pct": accel_sf, "accel_misalignment_rad": accel_mis}

    # Gyroscope, one row at a time: holds y = b_i + sum_{j != h} G_ij f_j; sweeps add A_ih omega n_h.
    g_base = b0["gyro_g_sensitivity_rad_s_per_m_s2_rows"].reshape(3, 3)
    gsf_base, gmis_base = b0["gyro_scale_factor_pct"] / 100.0, misalignment_matrix(b0["gyro_misalignment_rad"])
    ag_base = (1.0 + gsf_base)[:, None] * (np.eye(3) + gmis_base)
    segs = holds + sweeps
    f_all = np.array([s.specific_force_S_m_s2 for s in segs])
    w_s = np.array([s.rate_rad_s * n_s for s in segs])  # the nominal rate in S, 0 for the holds (nearly)
    drift = np.array([0.5 * (s.start_s + s.end_s) for s in segs]) - t_mid
    x = np.column_stack([np.ones(len(segs)), f_all[:, cols], drift] + ([w_s[:, h]] if sweeps else []))
    g, g_se, g_seen = g_base.copy(), np.full((3, 3), np.nan), np.zeros((3, 3), bool)
    ag, ag_se, ag_seen = ag_base.copy(), np.full((3, 3), np.nan), np.zeros((3, 3), bool)
    gbias, gbias_se = np.empty(3), np.empty(3)
    gyr_res = []
    for i in range(3):
        known = g_base[i, h] * f_all[:, h] + sum(ag_base[i, j] * w_s[:, j] for j in cols)
        if not sweeps:
            known = known + ag_base[i, h] * w_s[:, h]
        beta, se, res = _lstsq(x, np.array([s.gyro_rad_s[i] for s in segs]) - known)
        gbias[i], gbias_se[i] = beta[0], se[0]
        g[i, cols], g_se[i, cols], g_seen[i, cols] = beta[1:3], se[1:3], True
        if sweeps:
            ag[i, h], ag_se[i, h], ag_seen[i, h] = beta[4], se[4], True
        gyr_res.append(res)
    gyro_sf, gyro_mis = _matrix_estimates(ag, ag_se, ag_seen, b0["gyro_scale_factor_pct"], b0["gyro_misalignment_rad"])
    est |= {"gyro_turn_on_bias_rad_s": Estimate(gbias, gbias_se, np.ones(3, bool)),
            "gyro_scale_factor_pct": gyro_sf, "gyro_misalignment_rad": gyro_mis,
            "gyro_g_sensitivity_rad_s_per_m_s2_rows": Estimate(g.reshape(9), g_se.reshape(9), g_seen.reshape(9))}
    return StaticPoseFit(estimates=est, hinge_axis="xyz"[h], holds=holds, sweeps=sweeps,
                         accel_residual_rms_m_s2=float(np.sqrt(np.mean(np.square(acc_res)))),
                         gyro_residual_rms_rad_s=float(np.sqrt(np.mean(np.square(gyr_res)))))


def fit_run(run, frame: dict[str, np.ndarray], gravity_R_m_s2: np.ndarray, base: ImuParams) -> StaticPoseFit:
    """:func:`fit_static_poses` on a twin.runfolder.rundata.RunData (already read)."""
    if run.imu is None or len(run.imu.time_s) < 100:
        raise InputError(f"{run.path}: no IMU data (mav0/imu0/data.csv) to fit the static poses on")
    return fit_static_poses(run.trace["time_s"], run.trace["encoder_rad"], run.imu.time_s, run.imu.gyro_rad_s,
                            run.imu.accel_m_s2, frame, gravity_R_m_s2, base, where=str(run.path))


def apply(fit: StaticPoseFit, params: ImuParams) -> ImuParams:
    """params with every fixed key set to the fit (identified entries) or the base (the others)."""
    return dataclasses.replace(params, **{k: tuple(float(v) for v in e.value) for k, e in fit.estimates.items()})
