"""Fit the twin's parameters to hardware runs (numerics; the command is tools/calibrate.py).

Three fits, each from the run that shows its parameter best:

1. **Motor, from an identification run**: the open-loop chirp (``twin.run
   --profile chirp``) or the closed-loop sweep (``--profile sweep``, the same
   1-10 Hz band as an angle profile: the device's protocol plays motion
   profiles only, so on the rig this is the experiment).
   :func:`twin.identify.fit_second_order` fits G(s) = b0 / (s^2 + a1 s + a0)
   from the logged command to the velocity (the differentiated encoder on
   hardware); in closed loop the command is still the plant's input, so the
   output-error fit holds (on the twin: K within 1 %, g 0.02 %, L 6 % of the
   true values without friction). A regular or irregular run is refused: its
   slow waves leave K and g unseparated (fits seen 0.9-1.25x). A DC motor with R, L, K, J and driver
   gain g has G(s) = (g K / (L J)) / (s^2 + (R / L) s + K^2 / (L J))
   (assets/simulator/README.md), so with R fixed (datasheet) and J from the
   model (the hinge's joint-space inertia, plant.hinge_inertia_kg_m2):

       L = R / a1,   K = sqrt(a0 L J),   g = b0 L J / K.

   Three numbers fit three unknowns; R and J cannot be told apart from L, K, g
   by this experiment (only the ratios enter G), hence fixed.
2. **Coulomb friction, from a closed-loop profile run.** A 1-D least squares:
   the twin is re-run (the same profile, controller and encoder model, the
   motor of step 1) with friction f and the RMS difference between its encoder
   angle and the hardware's is minimised over f. Friction makes the sequence
   controller's steps wait at reversals (the schedule slips), which that
   difference sees strongly; the objective is not smooth at small f (encoder
   counts), so a log-spaced grid brackets the minimum and a bounded Brent
   search refines it. Each twin run costs about 0.4 s per 10 s of profile.
   **Cogging, from the same run** (:func:`fit_cogging`, see COGGING_*): its
   line in the command at cogging_poles x the rate, scaled by the twin's
   line for a known cogging; when it is seen, friction and cogging are fitted
   together (fit_friction(cogging=True)), since both make the schedule slip.
   On the twin: 3 mN m at 0.7 rad with 2 mN m of friction came back as
   2.96 mN m at 0.71 rad and 1.93 mN m (10 s regular run, 44 twin runs).
3. **IMU noise, from a static run.** The overlapping Allan deviation of each
   gyro and accelerometer axis (twin.allan.overlapping_adev) and its white-
   noise line (fit_noise) give the noise densities, as tools/allan.py does;
   only the white densities are replaced (a short static run does not reach
   the random-walk slope).

Why not ``mujoco.sysid``. It is in the wheel (mujoco/sysid) but (a) its
optional dependencies (absl and others, the ``mujoco[sysid]`` extra) are not
installed here: ``import mujoco.sysid`` leaves an empty namespace; (b) it fits
MJCF parameters by open-loop rollouts (mujoco.rollout, no Python callbacks),
while friction only shows in closed loop with the 10 kHz sequence controller
and the encoder in the loop, which twin.simulate runs step by step; (c) the
motor's part is three numbers of a linear transfer function that
twin.identify already fits (and checks against eq. 16). A 1-D search over
twin.simulate is simpler and runs the very loop the twin runs.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from scipy import optimize

from twin import allan, identify, plant, rundata, simulate
from twin.errors import InputError

# Friction search range: 0 to 20 mN m. assumption: above that the sequence
# controller cannot follow the profiles at all (10 mN m already slips by
# seconds in a 10 s regular run), so a hardware run that follows its profile
# lies inside.
FRICTION_MAX_N_M = 0.02
# 0 and ten log-spaced values from 0.1 mN m (a factor 1.8 apart): coarse enough
# to be cheap, fine enough that the minimum's neighbours bracket it.
FRICTION_GRID = np.concatenate([[0.0], np.geomspace(1e-4, FRICTION_MAX_N_M, 10)])


@dataclasses.dataclass(frozen=True)
class MotorFit:
    """The motor parameters mapped from a chirp fit.

    Attributes
    ----------
    motor : plant.MotorParams
        The base parameters with inductance, motor constant and driver gain replaced.
    model : identify.SecondOrderModel
        The fitted G(s).
    inertia_kg_m2 : float
        J used (from the MuJoCo model).
    rms_residual_rad_s : float
        The fit's velocity residual.
    """

    motor: plant.MotorParams
    model: identify.SecondOrderModel
    inertia_kg_m2: float
    rms_residual_rad_s: float


def motor_from_model(g: identify.SecondOrderModel, base: plant.MotorParams, inertia_kg_m2: float) -> plant.MotorParams:
    """L, K and g of a DC motor with base's R and the given J that has transfer function g.

    Parameters
    ----------
    g : identify.SecondOrderModel
        b0, a1, a0 of G(s), command -> rad/s.
    base : plant.MotorParams
        Supplies R and everything not fitted.
    inertia_kg_m2 : float
        Total inertia J about the axis.

    Returns
    -------
    plant.MotorParams
    """
    if not (g.a1 > 0 and g.a0 > 0 and g.b0 > 0):
        raise InputError(f"the chirp fit is not a stable positive-gain motor (b0 {g.b0:.4g}, a1 {g.a1:.4g}, a0 {g.a0:.4g})")
    inductance_h = base.resistance_ohm / g.a1
    k = math.sqrt(g.a0 * inductance_h * inertia_kg_m2)
    gain = g.b0 * inductance_h * inertia_kg_m2 / k
    return dataclasses.replace(base, inductance_h=inductance_h, torque_constant_n_m_a=k, driver_gain_v_per_unit=gain)


IDENTIFICATION_PROFILES = ("chirp", "sweep")


def identification_kind(run: rundata.RunData) -> str:
    """'chirp' (open loop) or 'sweep' (closed loop) for a run fit_motor accepts; InputError otherwise."""
    if run.meta.get("open_loop", run.meta.get("profile") == "chirp"):
        return "chirp"
    if run.meta.get("profile") == "sweep":
        return "sweep"
    raise InputError(f"{run.path}: the motor fit needs an identification run, the open-loop chirp or the closed-loop sweep "
                     f"(twin.run / tools/capture.py --profile sweep), got profile {run.meta.get('profile')!r}")


def fit_motor(chirp_run: str, base: plant.MotorParams, mount: plant.MountParams) -> MotorFit:
    """Fit the motor to an identification run folder (twin or hardware): open-loop chirp or closed-loop sweep.

    Raises
    ------
    InputError
        Not a run, not an identification run, or a fit that is no motor.
    """
    run = rundata.read_run(chirp_run)
    identification_kind(run)
    result = identify.fit_second_order(identify.load_trace(run.path))
    inertia = plant.hinge_inertia_kg_m2(plant.build_model(run.axis, base, mount))
    return MotorFit(motor=motor_from_model(result.model, base, inertia), model=result.model,
                    inertia_kg_m2=inertia, rms_residual_rad_s=result.rms_residual_rad_s)


def model_of(motor: plant.MotorParams, inertia_kg_m2: float) -> identify.SecondOrderModel:
    """G(s) of a DC motor: b0 = g K / (L J), a1 = R / L, a0 = K^2 / (L J) (the inverse of motor_from_model)."""
    lj = motor.inductance_h * inertia_kg_m2
    return identify.SecondOrderModel(b0=motor.driver_gain_v_per_unit * motor.torque_constant_n_m_a / lj,
                                     a1=motor.resistance_ohm / motor.inductance_h, a0=motor.torque_constant_n_m_a**2 / lj)


def refine_motor_for_friction(chirp_run: str, fit: MotorFit, friction_n_m: float, mount: plant.MountParams,
                              work_dir: str) -> MotorFit:
    """Take the friction's bias out of the chirp fit: one fixed-point step through the twin.

    Coulomb friction is not in the linear G(s), so a chirp (or sweep) of a motor with
    friction fits slightly different coefficients (seen: with 2 mN m, L 6 %
    and g 3.5 % low, which then pulls the friction fit 20 % low). The twin
    with the fitted motor and friction is run on the same chirp and fitted the
    same way; each coefficient of the hardware's fit is scaled by
    (the twin's true coefficient / its fitted one) and mapped back.

    Parameters
    ----------
    chirp_run : str
        The open-loop chirp run fitted by :func:`fit_motor`.
    fit : MotorFit
        That fit.
    friction_n_m : float
        Coulomb friction from :func:`fit_friction`.
    mount : plant.MountParams
        The mount.
    work_dir : str
        A scratch folder for the twin's chirp run.

    Returns
    -------
    MotorFit
        The corrected motor (its friction set).
    """
    import contextlib
    import io
    from pathlib import Path

    from twin import run as twin_run

    run = rundata.read_run(chirp_run)
    kind = identification_kind(run)
    hw_trace = identify.load_trace(run.path)
    velocity = "encoder" if hw_trace.velocity_source == "encoder_rad" else "rate"
    motor = dataclasses.replace(fit.motor, coulomb_friction_n_m=friction_n_m)
    params = Path(work_dir) / "motor_refine.toml"
    params.write_text(motor_toml(motor, {}, "scratch: twin/calibrate.py refine_motor_for_friction"))
    out = Path(work_dir) / "chirp_refine"
    # The same experiment on the twin: the chirp in open loop, the sweep through the controller.
    argv = ["--profile", kind, "--axis", run.axis, "--no-imu", "--quiet", "--motor-params", str(params), "--out", str(out),
            "--seed", str(int(run.meta.get("seed") or 0))]
    if run.meta.get("duration_s"):
        argv += ["--duration", repr(float(run.meta["duration_s"]))]
    with contextlib.redirect_stdout(io.StringIO()):
        twin_run.main(argv)
    sim = identify.fit_second_order(identify.load_trace(out, velocity)).model
    true = model_of(motor, fit.inertia_kg_m2)
    g = identify.SecondOrderModel(b0=fit.model.b0 * true.b0 / sim.b0, a1=fit.model.a1 * true.a1 / sim.a1,
                                  a0=fit.model.a0 * true.a0 / sim.a0)
    return MotorFit(motor=dataclasses.replace(motor_from_model(g, fit.motor, fit.inertia_kg_m2), coulomb_friction_n_m=friction_n_m),
                    model=g, inertia_kg_m2=fit.inertia_kg_m2, rms_residual_rad_s=fit.rms_residual_rad_s)


def simulate_encoder(axis: str, profile_name: str, duration_s: float, seed: int, motor: plant.MotorParams,
                     mount: plant.MountParams) -> tuple[np.ndarray, np.ndarray]:
    """The twin's encoder angle on a profile, as ``python -m twin.run`` would log it at 1 kHz (no IMU).

    Returns
    -------
    time_s, encoder_rad : np.ndarray
    """
    t, enc, _ = simulate_trace(axis, profile_name, duration_s, seed, motor, mount)
    return t, enc


def simulate_trace(axis: str, profile_name: str, duration_s: float, seed: int, motor: plant.MotorParams,
                   mount: plant.MountParams) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The twin's encoder angle and command on a profile, as ``python -m twin.run`` would log them at 1 kHz.

    Returns
    -------
    time_s, encoder_rad, command : np.ndarray
    """
    from twin.controller import SequenceController, load_controller
    from twin.encoder import Encoder, load_encoder
    from twin.run import build_profile

    prof = build_profile(profile_name, axis, duration_s, seed)
    controller = load_controller(None, None, command_limit=plant.command_limit(motor))
    # The encoder's stream of twin.run (the first of the seed's two).
    encoder_seed, _ = np.random.SeedSequence(seed).spawn(2)
    trace = simulate.run_loop(plant.build_model(axis, motor, mount), SequenceController(controller, prof.angle_rad),
                              Encoder(load_encoder(), np.random.default_rng(encoder_seed)), motor, 10,
                              initial_angle_rad=float(prof.angle_rad[0]))
    return trace.time_s, trace.column("encoder_rad"), trace.column("command")


@dataclasses.dataclass(frozen=True)
class FrictionFit:
    """Coulomb friction fitted to a profile run.

    Attributes
    ----------
    coulomb_friction_n_m : float
        The fit.
    rms_diff_rad : float
        RMS encoder difference twin - hardware at the fit.
    rms_diff_before_rad : float
        The same with the base friction.
    evaluations : int
        Twin runs used.
    cogging_amplitude_n_m, cogging_phase_rad : float or None
        The cogging that goes with the friction (fit_friction(cogging=True)); None otherwise.
    """

    coulomb_friction_n_m: float
    rms_diff_rad: float
    rms_diff_before_rad: float
    evaluations: int
    cogging_amplitude_n_m: float | None = None
    cogging_phase_rad: float | None = None


def fit_friction(profile_run: str, motor: plant.MotorParams, mount: plant.MountParams,
                 offset_s: float = 0.0, drift_ppm: float = 0.0, cogging: bool = False) -> FrictionFit:
    """1-D least squares of Coulomb friction on a closed-loop profile run's encoder angle.

    cogging: also fit the cogging at each friction tried (one step of
    :func:`fit_cogging`'s ratio, started from the previous friction's cogging),
    so that the friction is found with the cogging that goes with it: the two
    both make the schedule slip, and the cogging read from the command depends
    on the friction (1.9 to 3.7 mN m for a true 3 over 0 to 5 mN m of friction).
    The result's cogging fields are then set.

    The hardware run must be a named profile of twin.run (regular, irregular)
    with its duration and seed in meta.json. The fit compares sample by
    sample, so the run's clock is first put on the twin's with offset_s and
    drift_ppm (as twin.compare reports them for this run against a twin
    run); a 7 ms, 50 ppm clock left uncorrected moved the fit by 3 %.

    Raises
    ------
    InputError
        An open-loop or unnamed profile, or no encoder angle.
    """
    run, name, duration, seed = _profile_run(profile_run, "friction")
    # On the twin's clock (twin.alignment's model).
    t_hw = run.trace["time_s"] / (1.0 + drift_ppm * 1e-6) - offset_s
    enc_hw = run.trace["encoder_rad"]
    if not np.isfinite(enc_hw).any():
        raise InputError(f"{profile_run}/trace.csv: missing column 'encoder_rad'")
    cache: dict[float, float] = {}
    cogging_at: dict[float, complex] = {}
    if cogging:
        hw_signature = cogging_signature(run.trace["time_s"], enc_hw, run.trace["command"], motor.cogging_poles)
        warm = [complex(COGGING_REFERENCE_N_M, 0.0)]  # amplitude x exp(i phase)

    def with_cogging(m: plant.MotorParams, z: complex) -> plant.MotorParams:
        return dataclasses.replace(m, cogging_amplitude_n_m=abs(z), cogging_phase_rad=float(np.angle(z)))

    def rms_diff(f: float) -> float:
        f = float(max(f, 0.0))
        if f not in cache:
            m = dataclasses.replace(motor, coulomb_friction_n_m=f)
            if cogging:
                z = _cogging_step(run.axis, name, duration, seed, m, mount, warm[0], hw_signature)
                warm[0] = cogging_at[f] = z
                m = with_cogging(m, z)
            t, enc = simulate_encoder(run.axis, name, duration, seed, m, mount)
            d = rundata.resample(t, enc, t_hw) - enc_hw
            d = d[np.isfinite(d)]
            cache[f] = float(np.sqrt(np.mean(d**2))) if d.size else math.inf
        return cache[f]

    before = rms_diff(motor.coulomb_friction_n_m)
    values = [rms_diff(f) for f in FRICTION_GRID]
    i = int(np.argmin(values))
    lo, hi = FRICTION_GRID[max(i - 1, 0)], FRICTION_GRID[min(i + 1, len(FRICTION_GRID) - 1)]
    best = FRICTION_GRID[i]
    if hi > lo:
        res = optimize.minimize_scalar(rms_diff, bounds=(lo, hi), method="bounded", options={"xatol": 0.01 * max(best, 1e-5)})
        if res.fun < values[i]:
            best = float(res.x)
    rms = rms_diff(best)
    z = cogging_at.get(float(max(best, 0.0)))
    return FrictionFit(coulomb_friction_n_m=float(best), rms_diff_rad=rms, rms_diff_before_rad=before,
                       evaluations=len(cache) * (2 if cogging else 1),
                       cogging_amplitude_n_m=None if z is None else abs(z), cogging_phase_rad=None if z is None else float(np.angle(z)))


# Cogging. The dcmotor's cogging torque repeats cogging_poles times per turn
# (motor.toml), so in a profile run it is a line at poles x the rate in the
# command the controller needs: 264 x 0.04-0.3 rad/s = 2-13 Hz in the regular
# profile, where the loop follows the disturbance closely. High-passing at 4 Hz
# takes the waves (0.1-1 Hz) out of the command; regressing what is left on
# sin and cos of poles x the encoder angle gives one complex number, the
# cogging's signature. Its map to (amplitude, phase) is taken from the twin:
# the same profile with the fitted motor and a known cogging, the ratio of the
# two signatures scaling the known one, twice (seen on the twin: 3.0 mN m at
# 0.70 rad read 3.07 mN m at 0.67 rad after one step from 2 mN m at 0 rad).
COGGING_HIGHPASS_HZ = 4.0
COGGING_REFERENCE_N_M = 0.002  # assumption: the starting reference, of the order the fits find
COGGING_ROUNDS = 2
# Below this many times the signature of a twin without cogging (what the
# encoder's quantisation and the staircase leave in the regression) the
# cogging is not seen, and left at 0.
COGGING_DETECTION_FACTOR = 5.0


def cogging_signature(time_s: np.ndarray, encoder_rad: np.ndarray, command: np.ndarray, poles: int) -> complex:
    """Least-squares amplitudes of sin and cos(poles x angle) in the high-passed command, as sin + 1j cos."""
    from scipy import signal

    ok = np.isfinite(time_s) & np.isfinite(encoder_rad) & np.isfinite(command)
    t, angle, mc = time_s[ok], np.unwrap(encoder_rad[ok]), command[ok]
    if len(t) < 100:
        raise InputError("cogging: fewer than 100 rows with an encoder angle and a command")
    fs = 1.0 / float(np.median(np.diff(t)))
    sos = signal.butter(2, COGGING_HIGHPASS_HZ, "highpass", fs=fs, output="sos")
    x = np.column_stack([signal.sosfiltfilt(sos, np.sin(poles * angle)), signal.sosfiltfilt(sos, np.cos(poles * angle))])
    c, *_ = np.linalg.lstsq(x, signal.sosfiltfilt(sos, mc), rcond=None)
    return complex(c[0], c[1])


@dataclasses.dataclass(frozen=True)
class CoggingFit:
    """Cogging amplitude and phase fitted to a profile run (0 when below detection).

    Attributes
    ----------
    amplitude_n_m, phase_rad : float
        The fit (motor.toml's cogging_amplitude_n_m, cogging_phase_rad).
    signature : float
        |signature| of the hardware run.
    floor : float
        |signature| of the twin without cogging (the detection floor).
    detected : bool
        signature > COGGING_DETECTION_FACTOR x floor.
    evaluations : int
        Twin runs used.
    """

    amplitude_n_m: float
    phase_rad: float
    signature: float
    floor: float
    detected: bool
    evaluations: int


def fit_cogging(profile_run: str, motor: plant.MotorParams, mount: plant.MountParams) -> CoggingFit:
    """Cogging amplitude and phase from a closed-loop regular/irregular run's command and encoder (see COGGING_*).

    motor: the fitted motor (friction included); its cogging is replaced.

    Raises
    ------
    InputError
        An open-loop or unnamed profile, or no encoder angle or command.
    """
    run, name, duration, seed = _profile_run(profile_run, "cogging")
    hw = cogging_signature(run.trace["time_s"], run.trace["encoder_rad"], run.trace["command"], motor.cogging_poles)
    # The twin without cogging: what the regression finds when there is none (the detection floor).
    none = dataclasses.replace(motor, cogging_amplitude_n_m=0.0, cogging_phase_rad=0.0)
    floor = abs(cogging_signature(*simulate_trace(run.axis, name, duration, seed, none, mount), motor.cogging_poles))
    if not abs(hw) > COGGING_DETECTION_FACTOR * floor:
        return CoggingFit(0.0, 0.0, abs(hw), floor, False, 1)
    z = complex(COGGING_REFERENCE_N_M, 0.0)  # amplitude x exp(i phase)
    for _ in range(COGGING_ROUNDS):
        z = _cogging_step(run.axis, name, duration, seed, motor, mount, z, hw)
    return CoggingFit(abs(z), float(np.angle(z)), abs(hw), floor, True, 1 + COGGING_ROUNDS)


def _cogging_step(axis: str, name: str, duration_s: float, seed: int, motor: plant.MotorParams, mount: plant.MountParams,
                  z: complex, hw_signature: complex) -> complex:
    """One ratio step: the cogging z (amplitude x exp(i phase)) scaled by the hardware's signature over the twin's at z."""
    m = dataclasses.replace(motor, cogging_amplitude_n_m=abs(z), cogging_phase_rad=float(np.angle(z)))
    return z * hw_signature / cogging_signature(*simulate_trace(axis, name, duration_s, seed, m, mount), motor.cogging_poles)


def _profile_run(path: str, what: str) -> tuple[rundata.RunData, str, float, int]:
    """A closed-loop regular/irregular run with its profile name, duration and seed (as twin.run re-makes it)."""
    run = rundata.read_run(path)
    name = run.meta.get("profile")
    if run.meta.get("open_loop") or name not in ("regular", "irregular"):
        raise InputError(f"{path}: {what} needs a closed-loop regular or irregular run, got profile {name!r}")
    return run, name, float(run.meta.get("duration_s") or run.trace["time_s"][-1]), int(run.meta.get("seed") or 0)


def imu_noise(static_run: str) -> tuple[list[float], list[float]]:
    """White-noise densities of the gyro and accel axes of a static run, from their Allan deviations.

    Returns
    -------
    gyro_rad_s_rthz, accel_m_s2_rthz : list of 3 floats

    Raises
    ------
    InputError
        No IMU data, or a run that moves.
    """
    run = rundata.read_run(static_run)
    if run.imu is None or len(run.imu.time_s) < 100:
        raise InputError(f"{static_run}: no IMU data (mav0/imu0/data.csv) to fit the noise on")
    if run.meta.get("profile") not in (None, "static"):
        raise InputError(f"{static_run}: the IMU noise needs a static run, got profile {run.meta.get('profile')!r}")
    x = np.column_stack([run.imu.gyro_rad_s, run.imu.accel_m_s2])
    rate_hz = float(1.0 / np.median(np.diff(run.imu.time_s)))
    ad = allan.overlapping_adev(x, rate_hz)
    dens = [allan.fit_noise(ad, c).white_density for c in range(6)]
    return dens[:3], dens[3:]


def motor_toml(motor: plant.MotorParams, notes: dict[str, str], header: str) -> str:
    """A motor.toml-format file (one [motor] table, every key) with a comment per key."""
    lines = [f"# {h}" for h in header.splitlines()] + ["", "[motor]"]
    for f in dataclasses.fields(motor):
        v = getattr(motor, f.name)
        lines.append(f"# {notes.get(f.name, 'copied from the base motor file (its origin is given there)')}")
        lines.append(f"{f.name} = {v!r}")
    return "\n".join(lines) + "\n"
