"""Benchmark: a 20 s twin run against bare MuJoCo stepping of the same model, in one process.

    python tools/bench.py [--repeat 3]

Prints each figure (best of --repeat) and the ratios. Not a test: the
machines are noisy, so compare ratios measured in one run.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from twin import plant, profile, run, simulate  # noqa: E402
from twin.controller import SequenceController, load_controller  # noqa: E402
from twin.encoder import Encoder, load_encoder  # noqa: E402

CYCLES = 200_100  # a 20 s profile: 2001 table points of 100 cycles


def best(fn, repeat):
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="tools/bench.py", description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args(argv)
    motor = plant.load_motor()
    model = plant.build_model("pitch", motor)

    def bare_c():
        d = mujoco.MjData(model)
        mujoco.mj_step(model, d, nstep=CYCLES)

    def bare_python():
        d = mujoco.MjData(model)
        step = mujoco.mj_step
        ctrl = d.ctrl
        for _ in range(CYCLES):
            ctrl[0] = 0.0  # trivial controller
            step(model, d)

    prof = profile.model_profile("pitch", "regular", 20.0)
    params = load_controller(command_limit=plant.command_limit(motor))
    enc_params = load_encoder()

    def closed_loop():
        c = SequenceController(params, prof.angle_rad)
        simulate.run_loop(model, c, Encoder(enc_params, np.random.default_rng(0)), motor)

    tmp = Path(tempfile.mkdtemp())

    def full_run():
        with contextlib.redirect_stdout(io.StringIO()):
            run.main(["--profile", "regular", "--out", str(tmp / "run"), "--quiet"])

    def run_without_imu():
        with contextlib.redirect_stdout(io.StringIO()):
            run.main(["--profile", "regular", "--out", str(tmp / "noimu"), "--quiet", "--no-imu"])

    def whole_process():
        subprocess.run([sys.executable, "-m", "twin.run", "--profile", "regular", "--out", str(tmp / "proc"), "--quiet"], check=True, capture_output=True)

    t_c = best(bare_c, args.repeat)
    t_py = best(bare_python, args.repeat)
    t_loop = best(closed_loop, args.repeat)
    t_run = best(full_run, args.repeat)
    t_noimu = best(run_without_imu, args.repeat)
    t_proc = best(whole_process, args.repeat)
    us = 1e6 / CYCLES
    print(f"{'bare mj_step, nstep in C':42s} {t_c:7.3f} s  {t_c * us:6.2f} us/step")
    print(f"{'bare Python loop, trivial controller (a)':42s} {t_py:7.3f} s  {t_py * us:6.2f} us/step")
    print(f"{'closed loop: encoder + controller + step':42s} {t_loop:7.3f} s  {t_loop * us:6.2f} us/step")
    print(f"{'twin.run regular 20 s, files written (b)':42s} {t_run:7.3f} s  {t_run * us:6.2f} us/step")
    print(f"{'twin.run regular 20 s, --no-imu':42s} {t_noimu:7.3f} s  {t_noimu * us:6.2f} us/step")
    print(f"{'whole process, imports included':42s} {t_proc:7.3f} s")
    print(f"ratio (b)/(a) = {t_run / t_py:.2f}   closed loop/(a) = {t_loop / t_py:.2f}   (a)/C = {t_py / t_c:.2f}")
    print(f"IMU cost: run with IMU / without = {t_run / t_noimu:.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
