"""Baseline single-axis attitude estimators for the rig's IMU data (what users' filters should beat).

Each takes the gyro rate about the motor axis and the accelerometer's tilt
angle about it, sampled at dt, and returns the estimated angle [rad]:

- gyro_only: integration of the rate from the first tilt (drifts with the bias);
- accel_only: the tilt atan2 of the two accelerometer axes in the plane of
  rotation (noisy, and disturbed by the lever arm's tangential acceleration);
- complementary: a first-order blend of the two with time constant tau_s;
- kalman: an extended Kalman filter over the angle, the gyro bias and the
  two in-plane accelerometer biases;
- particle: a bootstrap particle filter over the same two states.

Noise figures come from the run's sensor.yaml (kalibr densities); the
measurement noise of the tilt also allows for the lever arm (see TILT_DISTURBANCE_RAD).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# Assumption: the accelerometer tilt is disturbed by the tangential
# acceleration r alpha of the off-axis IMU (30 mm, mount.toml) and by the
# on-chip low-pass lag (about 11 ms at the 20.8 Hz default) on a moving rotor:
# 0.01 rad of rms disturbance, measured on twin runs as the rms of
# (tilt - true angle) with the noise off.
TILT_DISTURBANCE_RAD = 0.01
# Assumption: a floor for the gyro bias random walk when sensor.yaml gives
# none or a tiny one: lets the filter follow the bias instability.
BIAS_WALK_FLOOR_RAD_S2_RTHZ = 1e-4
# Assumption: 1-sigma of the initial gyro bias, above the default turn-on
# bias sigma 8.7e-3 rad/s (imu.toml).
INITIAL_BIAS_SIGMA_RAD_S = 0.02
# Assumption: 1-sigma of the initial accelerometer biases, above the default
# turn-on sigma 0.2 m/s^2 (imu.toml).
INITIAL_ACCEL_BIAS_SIGMA_M_S2 = 0.3
# Assumption: the angle's process noise, 1e-3 rad/sqrt(s), well above the
# gyro's white noise (1.2e-4) so that the filter also absorbs the gyro's 1 %
# scale-factor and misalignment errors (imu.toml); chosen on a 6-run twin
# dataset, where it beat 1.2e-4 and 1e-2.
ANGLE_WALK_RAD_RTHZ = 1e-3
# Assumption: the accelerometer biases' random walk in the filter.
ACCEL_BIAS_WALK_M_S3_RTHZ = 1e-4
GRAVITY_M_S2 = 9.81  # MuJoCo's gravity in the model


@dataclass(frozen=True)
class NoiseFigures:
    """The kalibr figures of sensor.yaml that the filters use."""

    rate_hz: float
    gyro_noise_density_rad_s_rthz: float
    gyro_random_walk_rad_s2_rthz: float
    accel_noise_density_m_s2_rthz: float


def tilt_rad(accel_m_s2: np.ndarray, axis: str) -> np.ndarray:
    """Angle about the motor axis from the specific force in S.

    Pitch (sensor y on the motor axis): rotating by theta about S y turns the
    at-rest (0, 0, g) into (-g sin theta, 0, g cos theta). Roll (sensor x on
    it): (0, g sin theta, g cos theta).
    """
    a = np.asarray(accel_m_s2, dtype=float)
    if axis == "pitch":
        return np.arctan2(-a[:, 0], a[:, 2])
    return np.arctan2(a[:, 1], a[:, 2])


def motor_axis_rate(gyro_rad_s: np.ndarray, axis: str) -> np.ndarray:
    """The gyro component along the motor axis: S y for pitch, S x for roll."""
    return np.asarray(gyro_rad_s, dtype=float)[:, 1 if axis == "pitch" else 0]


def gyro_only(rate_rad_s: np.ndarray, tilt: np.ndarray, dt_s: float) -> np.ndarray:
    return tilt[0] + np.concatenate(([0.0], np.cumsum(rate_rad_s[:-1]) * dt_s))


def accel_only(rate_rad_s: np.ndarray, tilt: np.ndarray, dt_s: float) -> np.ndarray:
    return np.asarray(tilt, dtype=float).copy()


def complementary(rate_rad_s: np.ndarray, tilt: np.ndarray, dt_s: float, tau_s: float = 1.0) -> np.ndarray:
    """theta_k = a (theta_{k-1} + w dt) + (1 - a) tilt_k, a = tau / (tau + dt). tau: assumption, 1 s."""
    a = tau_s / (tau_s + dt_s)
    out = np.empty(len(tilt))
    theta = tilt[0]
    for k, (w, z) in enumerate(zip(rate_rad_s.tolist(), tilt.tolist())):
        if k:
            theta = a * (theta + w * dt_s) + (1.0 - a) * z
        out[k] = theta
    return out


def _measurement_var(noise: NoiseFigures) -> float:
    g = GRAVITY_M_S2
    white = noise.accel_noise_density_m_s2_rthz * np.sqrt(noise.rate_hz) / g  # per-sample tilt noise
    return white**2 + TILT_DISTURBANCE_RAD**2


def in_plane_accel(accel_m_s2: np.ndarray, axis: str) -> tuple[np.ndarray, np.ndarray, float]:
    """The two accelerometer axes in the plane of rotation and the sign of sin(theta) in the first.

    Pitch: a_x = -g sin(theta), a_z = g cos(theta); roll: a_y = g sin(theta), a_z = g cos(theta).
    """
    a = np.asarray(accel_m_s2, dtype=float)
    return (a[:, 0], a[:, 2], -1.0) if axis == "pitch" else (a[:, 1], a[:, 2], 1.0)


def kalman(rate_rad_s: np.ndarray, accel_m_s2: np.ndarray, axis: str, dt_s: float, noise: NoiseFigures) -> tuple[np.ndarray, np.ndarray]:
    """Extended Kalman filter over x = [theta, gyro bias, accel bias 1, accel bias 2].

    Predict theta' = w - b_g (biases constant up to a random walk); measure the
    two in-plane accelerometer axes, h = [s g sin(theta) + b_1, g cos(theta) + b_2].
    As the rotor swings, the gravity signature of an angle error changes while
    the accelerometer biases stay put, so the filter separates them: a tilt-only
    filter inherits the accelerometer's turn-on bias as an angle offset.
    Returns the angle and the gyro-bias estimates.
    """
    g = GRAVITY_M_S2
    a1, a2, sign = in_plane_accel(accel_m_s2, axis)
    r_axis = noise.accel_noise_density_m_s2_rthz**2 * noise.rate_hz + (TILT_DISTURBANCE_RAD * g) ** 2
    x = np.array([np.arctan2(sign * a1[0], a2[0]), 0.0, 0.0, 0.0])
    p = np.diag([r_axis / g**2, INITIAL_BIAS_SIGMA_RAD_S**2, INITIAL_ACCEL_BIAS_SIGMA_M_S2**2, INITIAL_ACCEL_BIAS_SIGMA_M_S2**2])
    walk = max(noise.gyro_random_walk_rad_s2_rthz, BIAS_WALK_FLOOR_RAD_S2_RTHZ)
    q = np.diag([ANGLE_WALK_RAD_RTHZ**2, walk**2, ACCEL_BIAS_WALK_M_S3_RTHZ**2, ACCEL_BIAS_WALK_M_S3_RTHZ**2]) * dt_s
    r = np.eye(2) * r_axis
    f = np.eye(4)
    f[0, 1] = -dt_s
    eye = np.eye(4)
    out_theta, out_bias = np.empty(len(a1)), np.empty(len(a1))
    for k in range(len(a1)):
        if k:
            x[0] += (rate_rad_s[k] - x[1]) * dt_s
            p = f @ p @ f.T + q
        c, s = np.cos(x[0]), np.sin(x[0])
        h = np.array([[sign * g * c, 0.0, 1.0, 0.0], [-g * s, 0.0, 0.0, 1.0]])
        innovation = np.array([a1[k] - (sign * g * s + x[2]), a2[k] - (g * c + x[3])])
        gain = p @ h.T @ np.linalg.inv(h @ p @ h.T + r)
        x = x + gain @ innovation
        p = (eye - gain @ h) @ p
        out_theta[k], out_bias[k] = x[0], x[1]
    return out_theta, out_bias


def particle(
    rate_rad_s: np.ndarray, tilt: np.ndarray, dt_s: float, noise: NoiseFigures, rng: np.random.Generator, n_particles: int = 300
) -> np.ndarray:
    """Bootstrap particle filter over (angle, bias), systematic resampling when ESS < N/2."""
    r = _measurement_var(noise)
    sigma_theta = noise.gyro_noise_density_rad_s_rthz * np.sqrt(dt_s)
    sigma_bias = max(noise.gyro_random_walk_rad_s2_rthz, BIAS_WALK_FLOOR_RAD_S2_RTHZ) * np.sqrt(dt_s)
    theta = tilt[0] + np.sqrt(r) * rng.standard_normal(n_particles)
    bias = INITIAL_BIAS_SIGMA_RAD_S * rng.standard_normal(n_particles)
    logw = np.zeros(n_particles)
    out = np.empty(len(tilt))
    n = len(tilt)
    # Draw every step's process noise up front (one generator, fixed order).
    noise_theta = rng.standard_normal((n, n_particles)) * sigma_theta
    noise_bias = rng.standard_normal((n, n_particles)) * sigma_bias
    offsets = rng.uniform(size=n)
    for k in range(n):
        if k:
            theta += (rate_rad_s[k] - bias) * dt_s + noise_theta[k]
            bias += noise_bias[k]
        logw += -0.5 * (tilt[k] - theta) ** 2 / r
        logw -= logw.max()
        w = np.exp(logw)
        w /= w.sum()
        out[k] = float(w @ theta)
        if 1.0 / float(w @ w) < n_particles / 2:
            positions = (offsets[k] + np.arange(n_particles)) / n_particles
            idx = np.minimum(np.searchsorted(np.cumsum(w), positions), n_particles - 1)
            theta, bias = theta[idx], bias[idx]
            logw = np.zeros(n_particles)
    return out


def true_angle_rad(q_RS: np.ndarray, axis: str) -> np.ndarray:
    """Angle about the motor axis from the ground-truth attitude.

    q_RS at zero angle is q0 (pitch: identity; roll: 90 deg about z, the
    sensor x on world y, assets/simulator); the relative rotation q0^-1 q is a
    rotation about the sensor's motor axis by the angle.
    """
    q = np.asarray(q_RS, dtype=float)
    if axis == "pitch":
        q0 = np.array([1.0, 0.0, 0.0, 0.0])
    else:
        q0 = np.array([np.cos(np.pi / 4), 0.0, 0.0, np.sin(np.pi / 4)])
    w0, v0 = q0[0], -q0[1:]  # conjugate
    w = w0 * q[:, 0] - q[:, 1:] @ v0
    v = w0 * q[:, 1:] + q[:, [0]] * v0 + np.cross(v0, q[:, 1:])
    component = v[:, 1] if axis == "pitch" else v[:, 0]
    return 2.0 * np.arctan2(component, w)


ESTIMATORS = ("gyro_only", "accel_only", "complementary", "kalman", "particle")


def estimate_all(gyro_rad_s, accel_m_s2, axis: str, dt_s: float, noise: NoiseFigures, seed: int = 0) -> dict[str, np.ndarray]:
    """Every baseline estimate of the angle about the motor axis."""
    w = motor_axis_rate(gyro_rad_s, axis)
    z = tilt_rad(accel_m_s2, axis)
    return {
        "gyro_only": gyro_only(w, z, dt_s),
        "accel_only": accel_only(w, z, dt_s),
        "complementary": complementary(w, z, dt_s),
        "kalman": kalman(w, accel_m_s2, axis, dt_s, noise)[0],
        "particle": particle(w, z, dt_s, noise, np.random.default_rng(seed)),
    }
