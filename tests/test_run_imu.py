"""The IMU files of `python -m twin.run` against rigid-body kinematics, the count scale and Allan analysis."""

import json
import re

import numpy as np
import pytest

from _params import ideal_rig_args, noiseless_encoder

from twin import run
from twin.sensor import allan, imu_config
from twin.params import default_path

GRAVITY_M_S2 = 9.81  # MuJoCo's default gravity, the model's (assets/simulator)


def load(path):
    return np.loadtxt(path, delimiter=",", comments="#")


def do_run(out, *args):
    assert run.main(["--out", str(out), "--quiet", *args]) == 0
    return out


def qmul(a, b):
    w1, x1, y1, z1 = a.T
    w2, x2, y2, z2 = b.T
    return np.stack(
        [w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2, w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
         w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2, w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2], axis=1)  # fmt: skip


def rotmat(q):
    w, x, y, z = q.T
    return np.stack(
        [np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
         np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
         np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1)], axis=1)  # fmt: skip


def kinematic_imu(folder):
    """Gyro and accelerometer implied by the ground truth: central differences of q_RS and p_RS_R."""
    d = load(folder / "mav0/imu0/data.csv")
    g = load(folder / "mav0/state_groundtruth_estimate0/data.csv")
    assert np.array_equal(d[:, 0], g[:, 0])
    h = (d[1, 0] - d[0, 0]) * 1e-9
    q, p = g[:, 4:8], g[:, 1:4]
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-12)
    w_S = 2 * qmul(q[1:-1] * [1, -1, -1, -1], (q[2:] - q[:-2]) / (2 * h))[:, 1:]
    a_R = (p[2:] - 2 * p[1:-1] + p[:-2]) / h**2
    f_S = np.einsum("nji,nj->ni", rotmat(q[1:-1]), a_R - [0, 0, -GRAVITY_M_S2])  # R^T (a - g)
    return d[1:-1, 1:4], w_S, d[1:-1, 4:7], f_S


@pytest.mark.parametrize("axis,sensor_axis", [("pitch", 1), ("roll", 0)])
def test_ideal_imu_is_rigid_body_kinematics_smooth_motion(tmp_path, axis, sensor_axis):
    # The open-loop chirp moves smoothly, so differentiation at 1 kHz is accurate:
    # accel to (w h)^2/12 of 9 m/s^2 at 10 Hz (2e-3); the gyro also shows MuJoCo's
    # semi-implicit step, q advanced with the new rate: alpha dt / 2 = 170 * 5e-5 = 8.5e-3 rad/s.
    # On the ideal rig: cogging's 264 cycles per revolution put 100+ Hz wiggles in
    # the motion that 1 kHz differences cannot follow (the closed-loop test below
    # runs on the shipped rig).
    out = do_run(tmp_path / "c", "--profile", "chirp", "--axis", axis, "--ideal-imu", "--duration", "10",
                 *ideal_rig_args(tmp_path))
    gyro, w_kin, accel, f_kin = kinematic_imu(out)
    assert np.max(np.abs(gyro - w_kin)) < 0.01
    assert np.max(np.abs(accel - f_kin)) < 0.004
    # The rotation is about the motor axis: sensor y for pitch, x for roll (docs/design.md).
    assert np.max(np.abs(gyro[:, sensor_axis])) > 2.0
    assert np.max(np.abs(np.delete(gyro, sensor_axis, axis=1))) == 0.0
    # Before the sweep has moved it, the level rotor reads +g on z (specific force, docs/design.md).
    np.testing.assert_allclose(accel[0], [0.0, 0.0, GRAVITY_M_S2], atol=0.05)


@pytest.mark.parametrize("axis", ["pitch", "roll"])
def test_ideal_imu_is_rigid_body_kinematics_closed_loop(tmp_path, axis):
    # In closed loop the 10 ms staircase makes the rotor's acceleration spiky
    # (docs/design.md), which 1 kHz differences smear: the bounds hold the rms.
    out = do_run(tmp_path / "r", "--profile", "irregular", "--axis", axis, "--ideal-imu", "--duration", "5")
    gyro, w_kin, accel, f_kin = kinematic_imu(out)
    assert np.sqrt(np.mean((gyro - w_kin) ** 2)) < 3e-3
    assert np.sqrt(np.mean((accel - f_kin) ** 2)) < 0.1
    assert np.max(np.abs(accel[:, 2] - f_kin[:, 2])) < 0.05  # radial: no staircase spikes


def test_counts_convert_exactly_and_stay_int16(tmp_path):
    out = do_run(tmp_path / "r", "--profile", "regular", "--duration", "3")
    data, raw = load(out / "mav0/imu0/data.csv"), load(out / "mav0/imu0/raw.csv")
    slip_cycles = json.loads((out / "meta.json").read_text())["slip"]["cycles"]
    assert np.array_equal(data[:, 0], raw[:, 0]) and len(data) == 3010 + round(slip_cycles / 10)
    assert np.all(np.diff(data[:, 0]) == 1_000_000)  # 1 kHz ODR, int64 ns
    counts = raw[:, 1:]
    assert counts.min() >= -32768 and counts.max() <= 32767 and np.all(counts == np.round(counts))
    params = imu_config.load_imu()
    np.testing.assert_array_equal(imu_config.counts_to_si(counts.astype(np.int16), params), data[:, 1:])
    # The documented scale: 250 dps over 32768 counts, 2 g over 32768 counts.
    assert imu_config.gyro_scale_rad_s(params) == pytest.approx(np.radians(250) / 32768)
    assert imu_config.accel_scale_m_s2(params) == pytest.approx(2 * 9.80665 / 32768)


def test_same_seed_same_bytes_other_seed_other_noise(tmp_path):
    files = ("mav0/imu0/data.csv", "mav0/imu0/raw.csv", "mav0/state_groundtruth_estimate0/data.csv", "trace.csv")
    a = do_run(tmp_path / "a", "--profile", "irregular", "--seed", "5", "--duration", "2")
    b = do_run(tmp_path / "b", "--profile", "irregular", "--seed", "5", "--duration", "2")
    # The seed draws the encoder's noise as well as the IMU's: with a noiseless
    # encoder two seeds give the same motion and other IMU noise.
    quiet = ["--encoder-params", str(noiseless_encoder(tmp_path))]
    c = do_run(tmp_path / "c", "--profile", "static", "--seed", "6", "--duration", "2", *quiet)
    d = do_run(tmp_path / "d", "--profile", "static", "--seed", "7", "--duration", "2", *quiet)
    e = do_run(tmp_path / "e", "--profile", "static", "--seed", "7", "--duration", "2")
    for f in files:
        assert (a / f).read_bytes() == (b / f).read_bytes(), f
    assert (c / "trace.csv").read_bytes() == (d / "trace.csv").read_bytes()  # same motion
    assert (c / files[0]).read_bytes() != (d / files[0]).read_bytes()  # other noise
    assert (d / "trace.csv").read_bytes() != (e / "trace.csv").read_bytes()  # the shipped encoder is noisy


def test_a_fast_profile_clips_the_gyro(tmp_path):
    # 0.5 sin(12 t) rad peaks at 6 rad/s, past the 250 deg/s (4.36 rad/s) range.
    src = tmp_path / "fast.csv"
    t = np.arange(0, 3, 0.005)
    src.write_text("time_s,angle_rad\n" + "".join(f"{x:.3f},{0.5 * np.sin(12 * x):.9f}\n" for x in t))
    out = do_run(tmp_path / "f", "--profile", str(src))
    meta = json.loads((out / "meta.json").read_text())
    sat = meta["saturation"]["imu_samples"]
    assert sat["gyro_y"] > 50 and sat["gyro_x"] == 0 and sat["accel_z"] == 0
    raw = load(out / "mav0/imu0/raw.csv")
    assert raw[:, 2].max() == 32767 and raw[:, 2].min() == -32768


def _imu_file(tmp_path, **replace):
    text = default_path("imu").read_text()
    for key, value in replace.items():
        text, n = re.subn(rf"(?m)^{key} = .*$", f"{key} = {value}", text)
        assert n == 1, key
    f = tmp_path / "imu.toml"
    f.write_text(text)
    return f


@pytest.mark.parametrize(
    "replace,message",
    [
        ({"gyro_range_dps": "300"}, "gyro_range_dps"),
        ({"gyro_noise_density_rad_s_rthz": "[-1e-4, 1e-4, 1e-4]"}, "gyro_noise_density_rad_s_rthz"),
    ],
)
def test_bad_imu_parameter_file(tmp_path, capsys, replace, message):
    from twin.cli import run_main

    f = _imu_file(tmp_path, **replace)
    assert run_main(run.main, ["--imu-params", str(f), "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0]
    assert not (tmp_path / "x").exists()


def test_unknown_key_in_imu_file(tmp_path, capsys):
    from twin.cli import run_main

    f = tmp_path / "imu.toml"
    f.write_text(default_path("imu").read_text().replace("[imu]\n", "[imu]\ngyro_colour = 3\n"))
    assert run_main(run.main, ["--imu-params", str(f), "--out", str(tmp_path / "x")]) == 2
    assert "unknown key 'gyro_colour'" in capsys.readouterr().err


@pytest.mark.slow
def test_static_run_allan_recovers_the_noise(tmp_path):
    # A 100 s static run with the Gauss-Markov term off and a random walk large
    # enough to dominate it: the white/walk crossing tau = sqrt(3) N / K is 0.1 s,
    # so many clusters pin the +1/2 line (over seeds 0-7 the fit's worst error was
    # 0.6 % on N and 16 % on K). With the shipped figures the crossing is near
    # 100 s and K needs hours of data (python -m twin.allan on a long static run).
    N_g, K_g, N_a, K_a = 1.2e-4, 2e-3, 1.5e-3, 2.6e-2
    f = _imu_file(
        tmp_path,
        gyro_noise_density_rad_s_rthz=f"[{N_g}, {N_g}, {N_g}]",
        gyro_random_walk_rad_s2_rthz=f"[{K_g}, {K_g}, {K_g}]",
        gyro_bias_sigma_rad_s="[0.0, 0.0, 0.0]",
        accel_noise_density_m_s2_rthz=f"[{N_a}, {N_a}, {N_a}]",
        accel_random_walk_m_s3_rthz=f"[{K_a}, {K_a}, {K_a}]",
        accel_bias_sigma_m_s2="[0.0, 0.0, 0.0]",
    )
    out = do_run(tmp_path / "s", "--profile", "static", "--duration", "100", "--imu-params", str(f), "--seed", "1")
    data = load(out / "mav0/imu0/data.csv")
    for ch in range(6):
        fit = allan.fit_noise(allan.overlapping_adev(data[:, 1 + ch], 1000.0))
        n, k = (N_g, K_g) if ch < 3 else (N_a, K_a)
        assert fit.white_density == pytest.approx(n, rel=0.10), ch
        assert fit.random_walk == pytest.approx(k, rel=0.30), ch
