"""The MuJoCo plant against independent truth: eq. (16), rigid-body formulas, statics.

Reference values are computed here from the paper's equation, textbook
formulas and the README's geometry, never read back from MuJoCo's own output.
"""

from __future__ import annotations

import dataclasses
import math

import mujoco
import numpy as np
import pytest

from twin.rig import plant
from twin.errors import InputError
from twin.params import default_path
from twin.shipped import shipped_assets_dir

DT_S = 1e-4
GRAVITY_M_S2 = 9.81

B0, A1, A0 = 1.1975e6, 576.4353, 1.1053e5  # eq. (16), typed in from the paper


def ideal(motor):
    """The shipped motor without friction or cogging: the plant that eq. (16) and
    the rigid-body formulas describe exactly (friction and cogging are tested on
    their own below)."""
    return dataclasses.replace(motor, coulomb_friction_n_m=0.0, cogging_amplitude_n_m=0.0)


@pytest.fixture(scope="module")
def shipped_motor():
    return plant.load_motor()


@pytest.fixture(scope="module")
def motor(shipped_motor):
    return ideal(shipped_motor)


def ideal_model(axis):
    return plant.build_model(axis, ideal(plant.load_motor()))


@pytest.fixture(scope="module")
def mount():
    return plant.load_mount()


def eq16_step(t_s):
    """Unit-step response of eq. (16), in closed form from its two poles."""
    p1, p2 = np.roots([1.0, A1, A0])
    t = np.asarray(t_s, dtype=float)
    y = B0 / A0 * (1.0 - (p2 * np.exp(p1 * t) - p1 * np.exp(p2 * t)) / (p2 - p1))
    return np.where(t > 0, y.real, 0.0)


def eq16_response(freq_hz):
    s = 2j * np.pi * np.asarray(freq_hz, dtype=float)
    return B0 / (s * s + A1 * s + A0)


def rot_y(angle_rad):
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(angle_rad):
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


# Sensor frame S in the rotor frame: pitch S = rotor; roll turned +90 deg about z.
SENSOR_IN_ROTOR = {"pitch": np.eye(3), "roll": rot_z(math.pi / 2)}


def sensor(model, data, name):
    adr = model.sensor(name).adr[0]
    return data.sensordata[adr:adr + model.sensor(name).dim[0]].copy()


def state_at(model, angle_rad=0.0, rate_rad_s=0.0, current_a=0.0, volts=0.0):
    data = mujoco.MjData(model)
    data.qpos[0], data.qvel[0], data.act[0], data.ctrl[0] = angle_rad, rate_rad_s, current_a, volts
    mujoco.mj_forward(model, data)
    return data


# ---------------------------------------------------------------- assets


def scene_files():
    return sorted(shipped_assets_dir().rglob("scene*.xml"))


def test_there_is_a_scene_per_orientation():
    names = {p.name for p in scene_files()}
    assert {"scene_pitch.xml", "scene_roll.xml"} <= names


@pytest.mark.parametrize("path", scene_files(), ids=lambda p: p.name)
def test_scene_steps_one_second_without_warnings(path):
    model = mujoco.MjModel.from_xml_path(str(path))
    data = mujoco.MjData(model)
    rng = np.random.default_rng(42)
    low, high = model.actuator_ctrlrange[:, 0], model.actuator_ctrlrange[:, 1]
    steps = int(round(1.0 / model.opt.timestep))
    for k in range(steps):
        if k % 10 == 0:  # a new random command every 1 ms, anywhere in the range
            data.ctrl[:] = rng.uniform(low, high)
        mujoco.mj_step(model, data)
    assert [w.number for w in data.warning] == [0] * len(data.warning)
    assert np.all(np.isfinite(data.qpos)) and np.all(np.isfinite(data.act))


@pytest.mark.parametrize("axis", plant.AXES)
def test_built_model_with_friction_and_cogging_steps_without_warnings(axis, motor):
    rough = dataclasses.replace(motor, viscous_damping_n_m_s_rad=2e-4, coulomb_friction_n_m=5e-3,
                                cogging_amplitude_n_m=3e-3, cogging_phase_rad=0.4)
    model = plant.build_model(axis, rough)
    data = mujoco.MjData(model)
    rng = np.random.default_rng(42)
    for k in range(int(round(1.0 / DT_S))):
        if k % 10 == 0:
            data.ctrl[0] = rng.uniform(-rough.supply_v, rough.supply_v)
        mujoco.mj_step(model, data)
    assert [w.number for w in data.warning] == [0] * len(data.warning)


@pytest.mark.parametrize("axis", plant.AXES)
def test_xml_numbers_equal_the_toml(axis, shipped_motor, mount):
    """The XML's own copies cannot drift from shipped_motor.toml and mount.toml."""
    raw = mujoco.MjModel.from_xml_path(str(plant.model_path(axis)))
    assert raw.opt.timestep == DT_S
    r, k = raw.actuator_gainprm[0, :2]
    assert r == pytest.approx(shipped_motor.resistance_ohm, rel=1e-12)
    assert k == pytest.approx(shipped_motor.torque_constant_n_m_a, rel=1e-12)
    # dcmotor stores the electrical time constant L / R.
    assert raw.actuator_dynprm[0, 0] * r == pytest.approx(shipped_motor.inductance_h, rel=1e-9)
    assert tuple(raw.actuator_biasprm[0, :3]) == pytest.approx(
        (shipped_motor.cogging_amplitude_n_m, shipped_motor.cogging_poles, shipped_motor.cogging_phase_rad))
    assert tuple(raw.actuator_ctrlrange[0]) == (-shipped_motor.supply_v, shipped_motor.supply_v)
    assert raw.dof_damping[0] == shipped_motor.viscous_damping_n_m_s_rad
    assert raw.dof_frictionloss[0] == shipped_motor.coulomb_friction_n_m
    assert plant.hinge_inertia_kg_m2(raw) == pytest.approx(shipped_motor.rotor_inertia_kg_m2, rel=1e-6)
    board = raw.body(plant.IMU_BOARD_BODY)
    assert tuple(board.pos) == pytest.approx(mount.imu_offset_m, abs=1e-12)
    assert raw.site("imu").bodyid[0] == board.id and not np.any(raw.site("imu").pos)
    assert board.mass[0] == pytest.approx(mount.board_mass_kg)
    assert raw.body(plant.COUNTERWEIGHT_BODY).mass[0] == pytest.approx(mount.board_mass_kg)


def test_pitch_and_roll_differ_only_in_the_board_orientation():
    pitch, roll = (mujoco.MjModel.from_xml_path(str(plant.model_path(a))) for a in plant.AXES)
    for field in ("body_pos", "body_mass", "body_inertia", "body_ipos", "body_iquat", "geom_size",
                  "geom_pos", "geom_quat", "geom_type", "geom_bodyid", "site_pos", "site_quat",
                  "jnt_axis", "dof_damping", "dof_frictionloss", "actuator_gainprm",
                  "actuator_biasprm", "actuator_dynprm", "actuator_ctrlrange", "sensor_type",
                  "sensor_objid"):
        np.testing.assert_array_equal(getattr(pitch, field), getattr(roll, field), err_msg=field)
    board = pitch.body(plant.IMU_BOARD_BODY).id
    others = np.arange(pitch.nbody) != board
    np.testing.assert_array_equal(pitch.body_quat[others], roll.body_quat[others])
    np.testing.assert_allclose(pitch.body_quat[board], [1, 0, 0, 0])
    np.testing.assert_allclose(roll.body_quat[board], [math.cos(math.pi / 4), 0, 0, math.sin(math.pi / 4)],
                               atol=1e-8)


@pytest.mark.parametrize("bad", ["yaw", "", "Pitch", None])
def test_build_model_refuses_an_unknown_axis(bad):
    with pytest.raises(InputError, match="pitch"):
        plant.build_model(bad)


# ---------------------------------------------------------------- parameters


def test_motor_set_reproduces_eq16(motor):
    r, lh, k = motor.resistance_ohm, motor.inductance_h, motor.torque_constant_n_m_a
    j, g = motor.rotor_inertia_kg_m2, motor.driver_gain_v_per_unit
    assert r / lh == pytest.approx(A1, rel=1e-8)
    assert k * k / (lh * j) == pytest.approx(A0, rel=1e-8)
    assert g * k / (lh * j) == pytest.approx(B0, rel=1e-8)
    assert r == 12.6  # GBM5108-120T datasheet
    assert motor.cogging_poles == math.lcm(24, 22)  # 24N22P
    assert plant.EQ16_B0 == B0 and plant.EQ16_A1 == A1 and plant.EQ16_A0 == A0


def test_inertia_from_rigid_body_formulas(motor, mount):
    """J from the README's geometry, by textbook formulas, equals the model's and motor.toml's."""

    def ring(rho, ro, ri, h, fill=1.0):
        m = rho * fill * math.pi * (ro * ro - ri * ri) * h
        return m, m * (ro * ro + ri * ri) / 2

    rotor = [ring(7850, 0.0300, 0.0285, 0.018), ring(7500, 0.0285, 0.0270, 0.015, 0.85),
             ring(2700, 0.0300, 0.0070, 0.002)]
    rotor_mass = sum(m for m, _ in rotor)
    rotor_j = sum(i for _, i in rotor)

    def box(m, x, z, r=0.0):  # about an axis parallel to y through its centre, then r away
        return m * (x * x + z * z) / 12 + m * r * r

    face = box(2700 * 0.040 * 0.003 * 0.0499, 0.040, 0.0499)
    shelf = box(2700 * 0.040 * 0.036 * 0.003, 0.040, 0.003, 0.02645)
    mb = mount.board_mass_kg
    board_com_r = mount.imu_offset_m[2] - 0.00125
    board = box(mb, 0.025, 0.0016, board_com_r)
    side = math.sqrt(mb / (8500 * 0.0016))
    counterweight = box(mb, side, 0.0016, board_com_r)
    j_formulas = rotor_j + face + 2 * shelf + board + counterweight

    assert rotor_mass == pytest.approx(0.0783992, rel=1e-5)
    assert j_formulas == pytest.approx(motor.rotor_inertia_kg_m2, rel=1e-5)
    for axis in plant.AXES:
        # The XML as shipped: its rotor inertial and MuJoCo's inertia of its box geoms.
        raw = mujoco.MjModel.from_xml_path(str(plant.model_path(axis)))
        assert raw.body(plant.ROTOR_BODY).mass[0] == pytest.approx(rotor_mass, rel=1e-5)
        assert raw.body(plant.ROTOR_BODY).inertia[1] == pytest.approx(rotor_j, rel=1e-5)
        assert plant.hinge_inertia_kg_m2(raw) == pytest.approx(j_formulas, rel=1e-5)
        # Built from the TOML: exactly motor.toml's J, and balanced (centre of mass on the axis).
        model = plant.build_model(axis)
        assert plant.hinge_inertia_kg_m2(model) == pytest.approx(motor.rotor_inertia_kg_m2, rel=1e-12)
        data = state_at(model)
        rotor_id = model.body(plant.ROTOR_BODY).id
        com, axis_point = data.subtree_com[rotor_id], data.xpos[rotor_id]
        assert abs(com[0] - axis_point[0]) < 1e-12 and abs(com[2] - axis_point[2]) < 1e-12


def test_moving_the_board_adds_its_m_r_squared(motor, mount):
    far = dataclasses.replace(mount, imu_offset_m=(0.0, 0.045, 0.050))
    model = plant.build_model("pitch", motor, far)
    # Board and counterweight each move from 28.75 mm to 48.75 mm from the axis.
    extra = 2 * mount.board_mass_kg * (0.04875 ** 2 - 0.02875 ** 2)
    assert plant.hinge_inertia_kg_m2(model) == pytest.approx(motor.rotor_inertia_kg_m2 + extra, rel=1e-9)
    data = state_at(model)
    assert abs(data.subtree_com[model.body(plant.ROTOR_BODY).id][2] - 0.1) < 1e-12
    np.testing.assert_allclose(data.site_xpos[model.site("imu").id], [0.0, 0.045, 0.1 + 0.050], atol=1e-12)


def test_too_small_inertia_is_refused(motor):
    with pytest.raises(InputError, match="rotor_inertia_kg_m2"):
        plant.build_model("pitch", dataclasses.replace(motor, rotor_inertia_kg_m2=1e-5))


def test_load_errors_are_one_line(tmp_path):
    bad = tmp_path / "motor.toml"
    bad.write_text("[motor]\nresistance_ohm = 12.6\n")
    with pytest.raises(InputError, match="missing key"):
        plant.load_motor(bad)
    text = default_path("motor").read_text()
    bad.write_text(text.replace("supply_v = 12.0", "supply_v = -12.0"))
    with pytest.raises(InputError, match="supply_v"):
        plant.load_motor(bad)
    with pytest.raises(InputError, match="no such parameter file"):
        plant.load_mount(tmp_path / "absent.toml")
    bad_mount = tmp_path / "mount.toml"
    bad_mount.write_text("[mount]\nimu_offset_m = [0.0, 0.03]\nboard_mass_kg = 0.0025\n")
    with pytest.raises(InputError, match="3 numbers"):
        plant.load_mount(bad_mount)


def test_command_and_voltage_limits(motor):
    g, vs = motor.driver_gain_v_per_unit, motor.supply_v
    assert plant.volts_from_command(1.0, motor) == pytest.approx(g)
    assert plant.volts_from_command(-0.5, motor) == pytest.approx(-0.5 * g)
    assert plant.volts_from_command(100.0, motor) == vs
    assert plant.volts_from_command(-100.0, motor) == -vs
    assert plant.command_limit(motor) == pytest.approx(vs / g)
    assert plant.command_limit(motor) == pytest.approx(2.392, abs=1e-3)


# ---------------------------------------------------------------- dynamics vs eq. (16)


def test_step_response_matches_eq16(motor):
    model = plant.build_model("pitch", motor)
    data = mujoco.MjData(model)
    steps = 1000  # 0.1 s: 30 time constants of the slow pole
    t_s, rate = np.empty(steps), np.empty(steps)
    for k in range(steps):
        data.ctrl[0] = plant.volts_from_command(1.0, motor)
        mujoco.mj_step(model, data)
        t_s[k], rate[k] = data.time, data.qvel[0]
    final = B0 / A0
    err = np.max(np.abs(rate - eq16_step(t_s))) / final
    # Semi-implicit Euler runs half a step ahead of the continuous response.
    err_half_step = np.max(np.abs(rate - eq16_step(t_s + DT_S / 2))) / final
    print(f"step response: max error {100 * err:.3f} % of final value, "
          f"{100 * err_half_step:.4f} % against eq. (16) half a step later")
    assert err < 0.01
    assert err_half_step < 5e-4
    assert rate[-1] == pytest.approx(final, rel=1e-6)


def test_frequency_response_matches_eq16(motor):
    """Drive sinusoids, fit the steady velocity's amplitude and phase, compare with eq. (16)."""
    model = plant.build_model("pitch", motor)
    amplitude = 0.2
    worst_mag, worst_phase = 0.0, 0.0
    for f_hz in (1.0, 2.0, 5.0, 10.0, 20.0, 50.0):
        data = mujoco.MjData(model)
        w = 2 * math.pi * f_hz
        settle = int(round(0.1 / DT_S))  # 30 time constants of the slow pole
        period = int(round(1.0 / (f_hz * DT_S)))
        measure = period * max(1, math.ceil(0.2 * f_hz))  # whole periods, at least 0.2 s
        t_s, rate = np.empty(measure), np.empty(measure)
        for k in range(settle + measure):
            # The command is set at the start of the step, as the controller does.
            data.ctrl[0] = plant.volts_from_command(amplitude * math.sin(w * data.time), motor)
            mujoco.mj_step(model, data)
            if k >= settle:
                t_s[k - settle], rate[k - settle] = data.time, data.qvel[0]
        basis = np.column_stack([np.sin(w * t_s), np.cos(w * t_s), np.ones_like(t_s)])
        (s_coef, c_coef, _), *_ = np.linalg.lstsq(basis, rate, rcond=None)
        measured = (s_coef + 1j * c_coef) / amplitude  # rate = Im(H e^{jwt}) for input Im(e^{jwt})
        ratio = measured / eq16_response(f_hz)
        mag_pct, phase_deg = 100 * (abs(ratio) - 1), math.degrees(np.angle(ratio))
        print(f"{f_hz:5.1f} Hz: magnitude {mag_pct:+.4f} %, phase {phase_deg:+.4f} deg")
        worst_mag, worst_phase = max(worst_mag, abs(mag_pct)), max(worst_phase, abs(phase_deg))
    # Measured: 0.02 % and 0.01 deg; eq. (16) fidelity asked for: 1 % and 1 deg.
    assert worst_mag < 0.1
    assert worst_phase < 0.1


def test_max_accel_matches_the_plant(motor):
    rough = dataclasses.replace(motor, viscous_damping_n_m_s_rad=2e-4, coulomb_friction_n_m=4e-3)
    model = plant.build_model("pitch", rough)
    k, r, vs = rough.torque_constant_n_m_a, rough.resistance_ohm, rough.supply_v
    for w in (0.5, 5.0, 20.0, -8.0):
        sign = math.copysign(1.0, w)
        current = sign * (vs - k * abs(w)) / r  # settled current at full supply, pushing forward
        data = state_at(model, rate_rad_s=w, current_a=current, volts=sign * vs)
        assert sign * data.qacc[0] == pytest.approx(plant.max_accel_rad_s2(rough, w), rel=1e-3)
    assert plant.max_accel_rad_s2(motor, 0.0) == pytest.approx(k * vs / (r * motor.rotor_inertia_kg_m2))
    assert plant.max_accel_rad_s2(motor, 2 * vs / k) < 0  # beyond the no-load speed


# ---------------------------------------------------------------- friction and cogging


def test_viscous_damping_lowers_the_steady_speed(motor):
    b = 1e-3
    model = plant.build_model("pitch", dataclasses.replace(motor, viscous_damping_n_m_s_rad=b))
    data = mujoco.MjData(model)
    volts = plant.volts_from_command(1.0, motor)
    for _ in range(3000):
        data.ctrl[0] = volts
        mujoco.mj_step(model, data)
    k, r = motor.torque_constant_n_m_a, motor.resistance_ohm
    assert data.qvel[0] == pytest.approx(k * volts / (k * k + r * b), rel=1e-4)


def test_coulomb_friction_brakes_and_holds(motor):
    c = 0.01
    model = plant.build_model("pitch", dataclasses.replace(motor, coulomb_friction_n_m=c))
    k, j = motor.torque_constant_n_m_a, motor.rotor_inertia_kg_m2
    # Sliding with no motor torque (no current, back-EMF balanced): decelerates at c / J.
    data = state_at(model, rate_rad_s=5.0, volts=k * 5.0)
    assert data.qacc[0] == pytest.approx(-c / j, rel=1e-3)
    # At rest, a torque of half the friction holds it to within half an encoder
    # count over 0.2 s (MuJoCo's dry friction is a soft constraint: it creeps).
    data = mujoco.MjData(model)
    for _ in range(2000):
        data.ctrl[0] = 0.5 * c * motor.resistance_ohm / k
        mujoco.mj_step(model, data)
    assert abs(data.qpos[0]) < 0.5 * 2 * math.pi / 16384 and abs(data.qvel[0]) < 1e-3
    # Above the friction it accelerates at (torque - c) / J.
    data = state_at(model, volts=2 * c * motor.resistance_ohm / k, current_a=2 * c / k)
    assert data.qacc[0] == pytest.approx(c / j, rel=1e-3)


def test_cogging_torque_has_264_periods(motor):
    amp, phase = 4e-3, 0.3
    model = plant.build_model("pitch", dataclasses.replace(motor, cogging_amplitude_n_m=amp,
                                                           cogging_phase_rad=phase))
    j = motor.rotor_inertia_kg_m2
    for angle in (0.0, 0.001, 0.37, -2.0):
        expected = amp * math.sin(264 * angle + phase)
        assert state_at(model, angle).qacc[0] * j == pytest.approx(expected, abs=1e-9)
        next_period = state_at(model, angle + 2 * math.pi / 264).qacc[0] * j
        assert next_period == pytest.approx(expected, abs=1e-9)


# ---------------------------------------------------------------- IMU: gravity, gyro, lever arm


@pytest.mark.parametrize("axis", plant.AXES)
def test_accelerometer_reads_gravity_in_the_sensor_frame(axis):
    model = ideal_model(axis)
    assert tuple(model.opt.gravity) == (0.0, 0.0, -GRAVITY_M_S2)
    for angle in (0.0, math.pi / 2, -math.pi / 2, math.pi, 0.7):
        data = state_at(model, angle)
        assert data.qacc[0] == pytest.approx(0.0, abs=1e-9)  # balanced, no torque: at rest
        r_rs = rot_y(angle) @ SENSOR_IN_ROTOR[axis]
        expected = r_rs.T @ np.array([0.0, 0.0, GRAVITY_M_S2])  # specific force, in S
        np.testing.assert_allclose(sensor(model, data, "accel"), expected, atol=1e-9)


def test_accelerometer_axes_at_level_and_90_degrees():
    """The headline cases, spelled out: level reads +g on z; 90 deg puts g on the right axis."""
    pitch, roll = ideal_model("pitch"), ideal_model("roll")
    g = GRAVITY_M_S2
    np.testing.assert_allclose(sensor(pitch, state_at(pitch), "accel"), [0, 0, g], atol=1e-9)
    np.testing.assert_allclose(sensor(roll, state_at(roll), "accel"), [0, 0, g], atol=1e-9)
    # Pitch +90 deg about +y: sensor x points down, so +g appears on -x.
    np.testing.assert_allclose(sensor(pitch, state_at(pitch, math.pi / 2), "accel"), [-g, 0, 0], atol=1e-9)
    # Roll +90 deg about +y: sensor y (world -x at zero) turns to point up: +g on +y.
    np.testing.assert_allclose(sensor(roll, state_at(roll, math.pi / 2), "accel"), [0, g, 0], atol=1e-9)


@pytest.mark.parametrize("axis, gyro_axis", [("pitch", 1), ("roll", 0)])
def test_gyro_reads_the_joint_rate_on_the_motor_axis(axis, gyro_axis):
    model = ideal_model(axis)
    for angle, rate in ((0.0, 2.5), (1.1, -7.0), (-3.0, 0.3)):
        expected = np.zeros(3)
        expected[gyro_axis] = rate
        np.testing.assert_allclose(sensor(model, state_at(model, angle, rate), "gyro"), expected, atol=1e-12)


@pytest.mark.parametrize("axis", plant.AXES)
def test_accelerometer_feels_the_lever_arm(axis, motor, mount):
    model = ideal_model(axis)
    model.opt.gravity[:] = 0.0  # leave only the lever-arm terms
    radius_m = math.hypot(mount.imu_offset_m[0], mount.imu_offset_m[2])
    assert radius_m == pytest.approx(0.030)
    k, w = motor.torque_constant_n_m_a, 10.0
    # Spin at constant speed: back-EMF balanced, no current, no torque.
    data = state_at(model, rate_rad_s=w, volts=k * w)
    for _ in range(1000):  # 0.1 s, 1 rad of rotation
        mujoco.mj_step(model, data)
        accel = sensor(model, data, "accel")
        np.testing.assert_allclose(accel, [0.0, 0.0, -w * w * radius_m], atol=1e-6)  # -3.0 m/s^2
    assert data.qvel[0] == pytest.approx(w, rel=1e-9)
    # Angular acceleration: tangential alpha r along the rotor's x (pitch: S x; roll: S -y).
    # (volts = R i holds the current at 0.5 A through the step).
    data = state_at(model, current_a=0.5, volts=motor.resistance_ohm * 0.5)
    alpha = data.qacc[0]
    assert alpha == pytest.approx(k * 0.5 / motor.rotor_inertia_kg_m2, rel=1e-9)
    tangential_s = SENSOR_IN_ROTOR[axis].T @ np.array([alpha * radius_m, 0.0, 0.0])
    np.testing.assert_allclose(sensor(model, data, "accel"), tangential_s, atol=1e-9)


def test_open_loop_trace_follows_the_trace_csv_convention(motor):
    model = plant.build_model("pitch", motor)
    trace = plant.simulate_open_loop(model, motor, np.full(1000, 0.5), log_every_steps=10)
    assert len(trace.time_s) == 100
    np.testing.assert_allclose(trace.time_s, np.arange(100) * 1e-3, atol=1e-12)
    assert trace.rate_rad_s[0] == 0.0 and trace.angle_rad[0] == 0.0  # state before the first command
    np.testing.assert_allclose(trace.rate_rad_s, 0.5 * eq16_step(trace.time_s + DT_S / 2), atol=5e-3)

