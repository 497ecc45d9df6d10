"""Twenty twin runs in memory, and the complementary filter's time constant fitted on them.

    python examples/fit_complementary.py            # about a minute on one core

The runs are irregular seas on both mountings, seeds 0-19, each on the
shipped rig and MAX21100 model (twin.simulate). The first 14 runs fit tau
(the one that minimises the RMS angle error against the ground truth); the
other 6 judge it, beside the filter's default tau = 1 s.
"""

from __future__ import annotations

import numpy as np

import twin
from twin.data import filters

TAUS_S = np.geomspace(0.002, 20.0, 41)  # the search grid [s]: from trusting the accelerometer to trusting the gyro
N_RUNS, N_FIT = 20, 14


def angle_error_rms_rad(run: twin.Run, axis: str, tau_s: float) -> float:
    """RMS of the complementary filter's angle minus the true angle about the motor axis, over one run."""
    s = run.imu
    dt_s = 1.0 / run.meta["params"]["imu"]["odr_hz"]
    estimate = filters.complementary(filters.motor_axis_rate(s.gyro_rad_s, axis), filters.tilt_rad(s.accel_m_s2, axis),
                                     dt_s, tau_s)
    truth = filters.true_angle_rad(run.groundtruth["q_RS"], axis)
    return float(np.sqrt(np.mean((estimate - truth) ** 2)))


def main() -> None:
    params = twin.load_params()  # read once, shared by every run
    runs = []
    for seed in range(N_RUNS):
        axis = ("pitch", "roll")[seed % 2]
        runs.append((twin.simulate("irregular", axis=axis, seed=seed, params=params), axis))
        print(f"\rsimulated {seed + 1}/{N_RUNS} runs", end="", flush=True)
    print()
    fit, held_out = runs[:N_FIT], runs[N_FIT:]
    cost = [np.mean([angle_error_rms_rad(r, axis, tau) for r, axis in fit]) for tau in TAUS_S]
    best = float(TAUS_S[int(np.argmin(cost))])
    for name, tau in (("fitted", best), ("default", 1.0)):
        rms = np.mean([angle_error_rms_rad(r, axis, tau) for r, axis in held_out])
        print(f"{name:8s} tau = {tau:6.3f} s: held-out RMS angle error {rms * 1e3:.3f} mrad")


if __name__ == "__main__":
    main()
