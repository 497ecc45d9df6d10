"""IMU figures from the twin.

    python -m twin.plot_imu RUN [RUN ...] --out docs/fig12_imu.png     # outputs like the paper's Fig. 12
    python -m twin.plot_imu --bandwidth docs/imu_bandwidth_twin.png    # the bandwidth setting against the staircase

The bandwidth figure runs the twin's regular pitch profile once and feeds the
same 10 kHz MuJoCo accelerometer rows through the MAX21100 model at three
accelerometer bandwidths (noise off, quantisation on), sampled at 1 kHz
phase-locked to the 10 ms table: a wide bandwidth passes the staircase's
100 Hz ripple, the default odr/48 removes it. (The aliasing of its 1 kHz
harmonics into an offset is shown on a synthetic input by
`python -m twin.allan --bandwidth-figure docs/imu_bandwidth.png`.)
"""

from __future__ import annotations

import dataclasses
from pathlib import Path


import numpy as np

from twin.sensor import imu, imu_config
from twin.cli import Parser, run_main
from twin.output import claim_file
from twin.errors import InputError
from twin.runfolder.layout import IMU_DATA
from twin.runfolder.runs import read_meta


def load_imu_run(folder: str) -> dict:
    meta = read_meta(folder)
    path = Path(folder) / IMU_DATA
    if not path.exists():
        raise InputError(f"{folder}: no {IMU_DATA}")
    data = np.loadtxt(path, delimiter=",", comments="#", ndmin=2)
    if data.shape[1] != 7:
        raise InputError(f"{path}: expected 7 columns (EuRoC imu), got {data.shape[1]}")
    gyro_range = meta.get("params", {}).get("imu", {}).get("gyro_range_dps", 250)
    return {
        "label": f"{meta.get('axis')} {meta.get('profile')} ({meta.get('source')})",
        "axis": meta.get("axis", "pitch"),
        "time_s": (data[:, 0] - data[0, 0]) * 1e-9,
        "gyro_rad_s": data[:, 1:4],
        "accel_m_s2": data[:, 4:7],
        "gyro_limit_rad_s": np.radians(gyro_range),
    }


def bandwidth_runs() -> list[dict]:
    from twin.sea import profile
    from twin.rig import loop, plant
    from twin.rig.controller import SequenceController, load_controller
    from twin.rig.encoder import Encoder, load_encoder

    motor = plant.load_motor()
    model = plant.build_model("pitch", motor)
    prof = profile.model_profile("pitch", "regular", 20.0)
    params = load_controller(command_limit=plant.command_limit(motor), torque_per_command_n_m=plant.torque_per_command(motor))
    controller = SequenceController(params, prof.angle_rad)
    trace = loop.run_loop(model, controller, Encoder(load_encoder(), np.random.default_rng(0)), motor)
    t, gyro, accel = trace.full_time_s, trace.sensor("gyro"), trace.sensor("accel")
    base = imu_config.ideal(imu_config.load_imu())
    runs = []
    for divisor in (3, 9, 48):  # the chip's accelerometer bandwidth steps odr/3, /9, /48
        bw = base.odr_hz / divisor
        params = dataclasses.replace(base, lowpass_enabled=True, quantization_enabled=True, accel_bandwidth_hz=bw)
        s = imu.Max21100(params, np.random.default_rng(0)).process(t, gyro, accel)
        # The staircase ripple that reaches the output: the samples less their
        # own 10-sample (one table step) moving average, which keeps the motion.
        x = s.accel_m_s2[:, 0]
        ripple = float(np.sqrt(np.mean((x[5:-4] - np.convolve(x, np.ones(10) / 10, mode="valid")) ** 2)))
        runs.append({
            "label": f"odr/{divisor} = {bw:.1f} Hz: ripple {ripple * 1e3:.0f} mm/s$^2$ rms",
            "axis": "pitch", "time_s": s.time_s, "accel_m_s2": s.accel_m_s2, "ripple_m_s2": ripple,
            "truth_t": t, "truth": accel[:, 0],
        })
        print(f"accel bandwidth {bw:6.1f} Hz: 100 Hz staircase ripple on x {ripple * 1e3:.1f} mm/s^2 rms")
    return runs


def main(argv=None) -> int:
    parser = Parser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="*", help="run folders with mav0/imu0/data.csv")
    parser.add_argument("--out", help="PNG for the Fig. 12-like figure of the runs")
    parser.add_argument("--bandwidth", help="PNG for the bandwidth-setting figure (runs the twin)")
    args = parser.parse_args(argv)
    if not args.bandwidth and not (args.runs and args.out):
        raise InputError("give run folders with --out, or --bandwidth PNG")
    if args.runs and not args.out:
        raise InputError("--out PNG is needed for the run folders")
    for png in (args.out if args.runs else None, args.bandwidth):
        if png:
            claim_file(png, inputs=args.runs or ())  # before any work: a file of the user's there is refused
    from twin.viewing import plots

    if args.runs:
        fig = plots.imu_figure([load_imu_run(r) for r in args.runs], "MAX21100 outputs on the twin (paper Fig. 12)")
        plots.save(fig, args.out)
        print(f"wrote {args.out}")
    if args.bandwidth:
        fig = plots.bandwidth_figure(bandwidth_runs(), (10.0, 10.05), "Accelerometer bandwidth against the 10 ms staircase (twin, regular pitch, 1 kHz phase-locked)")
        plots.save(fig, args.bandwidth)
        print(f"wrote {args.bandwidth}")
    return 0


if __name__ == "__main__":
    raise SystemExit(run_main(main))
