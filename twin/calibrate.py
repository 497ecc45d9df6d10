"""Fit the twin's motor and IMU parameters to hardware runs; write files twin.run takes back.

    python -m twin.calibrate --chirp HW_CHIRP --profile-run HW_REGULAR --static HW_STATIC --out calib/
    python -m twin.run --profile regular --motor-params calib/motor.toml --imu-params calib/imu.toml

Each input is a run folder (hardware, or any run) and each is optional:

    --chirp/--sweep an identification run: the open-loop chirp (twin.run --profile
                   chirp) or the closed-loop sweep, which is what the rig can play
                   (python -m twin.capture --profile sweep): driver gain, inductance and
                   motor constant (R fixed, J from the model; twin/validation/calibrate.py says how)
    --profile-run  a closed-loop regular/irregular run: Coulomb friction and cogging
                   from its torque balance, with the motor of --chirp
                   Both fits' biases are read off --replicas twin repeats of the two
                   experiments and taken out; their spread gives each fitted value's
                   uncertainty (+-2 standard deviations, in calibration.md and the
                   fitted files' comments)
    --static       a static run: the gyro and accelerometer white-noise densities
                   (Allan deviation, as python -m twin.allan)
    --static-poses a run of assets/profiles/static_poses.csv (holds about the hinge and
                   constant-rate sweeps): the biases, scale factors, misalignment and
                   g-sensitivity the one-axis rig can see, written as imu.toml's fixed
                   keys (twin/sensor/imu_calibration.py says which; the others stay at base)

Written to --out: motor.toml, imu.toml (every value of the base files, the
fitted ones marked "fitted: python -m twin.calibrate ..."), calibration.json
and calibration.md. Unless --no-check, the twin is then re-run with the base
and with the fitted files on each input's profile, both compared with the
hardware run (twin.compare), and calibration.md says by how much every
comparison figure moved. Numerics: twin/validation/calibrate.py (why mujoco.sysid is not
used is in its docstring).
"""

from __future__ import annotations

import dataclasses
import shlex
import sys
import tempfile
from pathlib import Path


from twin.rig import plant
from twin.sensor import groundtruth, imu_calibration, imu_config
from twin.runfolder import csvio, rundata
from twin.validation import calibrate
from twin.params import default_path
from twin.cli import Parser, run_main
from twin.output import atomic_dir, claim_folder
from twin.errors import InputError


def parse_args(argv):
    p = Parser(description=__doc__.splitlines()[0])
    p.add_argument("--chirp", "--sweep", dest="chirp", default=None,
                   help="identification run folder: the open-loop chirp, or the closed-loop sweep the rig can play "
                        "(--profile sweep); motor constant, inductance, driver gain")
    p.add_argument("--profile-run", default=None, help="closed-loop regular/irregular run folder (Coulomb friction, cogging)")
    p.add_argument("--static", default=None, help="static run folder with IMU data (noise densities)")
    p.add_argument("--static-poses", default=None, help="run folder of assets/profiles/static_poses.csv with IMU data "
                                                        "(biases, scale factors, misalignment)")
    p.add_argument("--motor-params", default=None, help="base motor TOML (default assets/params/motor.toml)")
    p.add_argument("--imu-params", default=None, help="base IMU TOML (default assets/params/imu.toml)")
    p.add_argument("--mount-params", default=None, help="mount TOML (default assets/params/mount.toml)")
    p.add_argument("--out", required=True, help="folder to write motor.toml, imu.toml, calibration.json/.md")
    p.add_argument("--replicas", type=int, default=calibrate.REPLICAS,
                   help=f"twin repeats per bias round for the motor and friction fits' bias and uncertainty (default {calibrate.REPLICAS})")
    p.add_argument("--no-check", action="store_true", help="skip re-running the twin to measure the improvement")
    args = p.parse_args(argv)
    if not 2 <= args.replicas <= 100:
        raise InputError(f"--replicas must be 2-100, got {args.replicas}")
    if not (args.chirp or args.profile_run or args.static or args.static_poses):
        raise InputError("give at least one of --chirp, --profile-run, --static, --static-poses")
    return args


# The figures of a comparison that calibration should shrink (smaller is closer).
CHECKED = ("angle_residual_rms_rad", "tracking_rmse_diff_rad", "tracking_maxe_diff_rad", "noise_density_ratio",
           "gyro_residual_rms_rad_s", "accel_residual_rms_m_s2")


def _twin_like(hw: rundata.RunData, out: Path, motor_path: Path, imu_path: Path) -> Path:
    """A twin run of the hardware run's profile, axis, duration and seed with the given files."""
    import twin

    name = str(hw.meta.get("profile"))
    params = twin.load_params(motor=motor_path, imu_path=imu_path, sea=name in ("regular", "irregular"))
    duration = float(hw.meta["duration_s"]) if hw.meta.get("duration_s") else None
    run = twin.simulate(name, hw.axis, int(hw.meta.get("seed") or 0), duration, params, imu=None if hw.imu is None else "default")
    return run.write(out)


def check_improvement(hw_dir: str, base: tuple[Path, Path], fitted: tuple[Path, Path], work: Path) -> dict:
    """Compare the hardware run with a base twin run and a fitted one; the change of each figure."""
    from twin import compare

    hw = rundata.read_run(hw_dir)
    out = {}
    for label, (motor_path, imu_path) in (("base", base), ("fitted", fitted)):
        twin_dir = _twin_like(hw, work / f"{Path(hw_dir).name}_{label}", motor_path, imu_path)
        _, _, _, result = compare.compare(hw_dir, twin_dir)
        out[label] = {n: c["value"] for n, c in result["verdict"]["checks"].items()}
    changes = {}
    for n in CHECKED:
        if n in out["base"] and n in out["fitted"]:
            b, f = out["base"][n], out["fitted"][n]
            # For the ratio, closeness is the distance from 1.
            db, df = (b - 1.0, f - 1.0) if n == "noise_density_ratio" else (b, f)
            changes[n] = {"base": b, "fitted": f, "reduction_pct": 100.0 * (1.0 - df / db) if db > 0 else 0.0}
    return changes


def main(argv=None) -> int:
    args = parse_args(argv)
    claim_folder(args.out, inputs=(args.chirp, args.profile_run, args.static, args.static_poses))  # before the fits
    cmd = "python -m twin.calibrate " + " ".join(shlex.quote(a) for a in (argv if argv is not None else sys.argv[1:]))
    base_motor_path = Path(args.motor_params) if args.motor_params else Path(default_path("motor"))
    base_imu_path = Path(args.imu_params) if args.imu_params else Path(default_path("imu"))
    motor = plant.load_motor(base_motor_path)
    mount = plant.load_mount(args.mount_params)
    imu_params = imu_config.load_imu(base_imu_path)
    summary: dict = {"command": cmd, "base_motor": str(base_motor_path), "base_imu": str(base_imu_path)}
    notes: dict[str, str] = {}
    synthetic = any(d and rundata.read_run(d).meta.get("synthetic")
                    for d in (args.chirp, args.profile_run, args.static, args.static_poses))

    if args.chirp or args.profile_run:
        what = " and ".join(w for w, d in (("the motor", args.chirp), ("friction and cogging", args.profile_run)) if d)
        print(f"fitting {what}, then {calibrate.BIAS_ROUNDS} x {args.replicas} twin repeats for the bias and the "
              "uncertainty ...", file=sys.stderr)
        rig = calibrate.fit_rig(args.chirp, args.profile_run, motor, mount, args.replicas,
                                progress=lambda line: print(f"  {line}", file=sys.stderr))
        motor = rig.motor
        how = (f"bias from {calibrate.BIAS_ROUNDS} x {rig.replicas} twin repeats taken out; +- {calibrate.COVERAGE_K:g} "
               "standard deviations of theirs")
        for k, u in rig.uncertainty.items():
            source = (f"chirp G(s) fit, R fixed, J {rig.inertia_kg_m2:.6g} kg m^2 from the model" if k in calibrate.RIG_KEYS[:3]
                      else "the profile run's torque balance")
            notes[k] = f"fitted: {cmd} ({source}; {how}): {getattr(motor, k):.6g} +- {u:.2g}"
        summary["rig"] = {"replicas": rig.replicas, "bias_rounds": calibrate.BIAS_ROUNDS, "coverage_k": calibrate.COVERAGE_K,
                          "inertia_kg_m2": rig.inertia_kg_m2, "resistance_ohm": motor.resistance_ohm,
                          "fitted": {k: getattr(motor, k) for k in rig.uncertainty}, "uncertainty": rig.uncertainty,
                          "first_pass": rig.first_pass, "bias": rig.bias}
        if rig.model is not None:
            summary["rig"]["model"] = {"b0": rig.model.b0, "a1": rig.model.a1, "a0": rig.model.a0}
    if args.static:
        print(f"fitting the IMU noise to {args.static} ...", file=sys.stderr)
        gyro, accel = calibrate.imu_noise(args.static)
        imu_params = dataclasses.replace(imu_params, gyro_noise_density_rad_s_rthz=tuple(gyro), accel_noise_density_m_s2_rthz=tuple(accel))
        summary["imu"] = {"gyro_noise_density_rad_s_rthz": gyro, "accel_noise_density_m_s2_rthz": accel}
    if args.static_poses:
        print(f"fitting the IMU's biases, scale factors and misalignment to {args.static_poses} ...", file=sys.stderr)
        poses = rundata.read_run(args.static_poses)
        # Gravity's direction in S from the nominal mount's kinematics (the model's hinge frame and gravity).
        pose_model = plant.build_model(poses.axis, motor, mount)
        pose_fit = imu_calibration.fit_run(poses, groundtruth.hinge_frame(pose_model), pose_model.opt.gravity, imu_params)
        imu_params = imu_calibration.apply(pose_fit, imu_params)
        summary["imu_static_poses"] = {
            "run": str(args.static_poses), "hinge_axis": pose_fit.hinge_axis, "holds": len(pose_fit.holds),
            "sweeps": len(pose_fit.sweeps), "accel_residual_rms_m_s2": pose_fit.accel_residual_rms_m_s2,
            "gyro_residual_rms_rad_s": pose_fit.gyro_residual_rms_rad_s,
            "estimates": {k: e.as_dict() for k, e in pose_fit.estimates.items()}}

    tag = " from SYNTHETIC fixtures (twin/validation/synthetic.py), not real hardware" if synthetic else ""
    motor_text = calibrate.motor_toml(motor, {k: notes.get(k, f"copied from {base_motor_path}") for k in notes} | {},
                                      header=f"Motor parameters fitted by `{cmd}`{tag}.\nUnfitted values are copied from {base_motor_path}, where their origin is given.")
    imu_comments = {k: f"fitted: {cmd} (white-noise line of the Allan deviation)" for k in
                    (("gyro_noise_density_rad_s_rthz", "accel_noise_density_m_s2_rthz") if args.static else ())}
    if args.static_poses:
        for k, e in pose_fit.estimates.items():
            left = [str(i) for i, seen in enumerate(e.identified) if not seen]
            imu_comments[k] = (f"fitted by python -m twin.calibrate --static-poses: {cmd} (linear least squares over "
                               f"{len(pose_fit.holds)} holds and {len(pose_fit.sweeps)} sweeps, twin/sensor/imu_calibration.py)"
                               + (f"\nentries {', '.join(left)} (0-based) not seen by the one-axis rig: left at base "
                                  f"({base_imu_path}'s fixed value, else 0, the mean of its per-seed draw)" if left else ""))
    imu_text = imu_config.imu_toml(imu_params, header=f"MAX21100 parameters fitted by `{cmd}`{tag}.\nUnfitted values are copied from {base_imu_path}.",
                            comments=imu_comments)
    summary["synthetic"] = synthetic
    out = Path(args.out)
    with atomic_dir(out) as tmp:
        (tmp / "motor.toml").write_text(motor_text)
        (tmp / "imu.toml").write_text(imu_text)
        plant.load_motor(tmp / "motor.toml")  # what twin.run will read back
        imu_config.load_imu(tmp / "imu.toml")
        if not args.no_check:
            with tempfile.TemporaryDirectory() as work:
                summary["improvement"] = {}
                for d in (args.chirp, args.profile_run, args.static, args.static_poses):
                    if d:
                        print(f"re-running the twin on {d}'s profile, base and fitted ...", file=sys.stderr)
                        summary["improvement"][str(d)] = check_improvement(
                            d, (base_motor_path, base_imu_path), (tmp / "motor.toml", tmp / "imu.toml"), Path(work))
        csvio.write_json(tmp / "calibration.json", summary)
        (tmp / "calibration.md").write_text(report(summary))
    print(report(summary))
    print(f"wrote {out}/motor.toml, imu.toml, calibration.json, calibration.md")
    return 0


def report(summary: dict) -> str:
    """calibration.md: the fitted values and the comparison figures before and after."""
    lines = ["# Calibration", "", f"`{summary['command']}`", ""]
    if summary["synthetic"]:
        lines += ["**SYNTHETIC**: fitted to SYNTHETIC runs (made from twin runs, or captured from the virtual device), not to real hardware.", ""]
    if "rig" in summary:
        r = summary["rig"]
        lines += [f"- motor and friction, value +- {r['coverage_k']:g} standard deviations of {r['replicas']} twin repeats "
                  f"(after {r['bias_rounds']} rounds of taking their bias out):"]
        if "model" in r:
            m = r["model"]
            lines.append(f"  - identification fit G(s): b0 {m['b0']:.6g}, a1 {m['a1']:.6g}, a0 {m['a0']:.6g} "
                         f"(R {r['resistance_ohm']:g} ohm fixed, J {r['inertia_kg_m2']:.6g} kg m^2)")
        for k, v in r["fitted"].items():
            lines.append(f"  - {k}: {v:.6g} +- {r['uncertainty'][k]:.2g} (first pass {r['first_pass'][k]:.6g})")
    if "imu" in summary:
        i = summary["imu"]
        lines += ["- gyro noise density [rad/s/sqrt(Hz)]: " + ", ".join(f"{v:.4g}" for v in i["gyro_noise_density_rad_s_rthz"]),
                  "- accel noise density [m/s^2/sqrt(Hz)]: " + ", ".join(f"{v:.4g}" for v in i["accel_noise_density_m_s2_rthz"])]
    if "imu_static_poses" in summary:
        sp = summary["imu_static_poses"]
        lines += [f"- static poses ({sp['holds']} holds, {sp['sweeps']} sweeps; hinge on the sensor's {sp['hinge_axis']}; "
                  f"residual rms accel {sp['accel_residual_rms_m_s2']:.3g} m/s^2, gyro {sp['gyro_residual_rms_rad_s']:.3g} rad/s), "
                  "value +- standard error, 'base' where the rig cannot see it:"]
        for k, e in sp["estimates"].items():
            cells = [(f"{v:.6g} +- {se:.2g}" if se is not None else f"{v:.6g}") if seen else f"{v:.6g} (base)"
                     for v, se, seen in zip(e["value"], e["std_error"], e["identified"])]
            lines.append(f"  - {k}: " + ", ".join(cells))
    for run, changes in (summary.get("improvement") or {}).items():
        lines += ["", f"## Comparison with `{run}`: twin with base vs fitted files", "",
                  "| figure | base | fitted | closer by |", "|---|---|---|---|"]
        lines += [f"| {n} | {c['base']:.4g} | {c['fitted']:.4g} | {c['reduction_pct']:.1f} % |" for n, c in changes.items()]
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    sys.exit(run_main(main))
