"""Benchmark: dataset generation against mujoco.batch stepping the same model with a trivial controller.

    python tools/bench_dataset.py [--runs 200] [--workers 2]

Prints the batch figure (us per simulation-step), the dataset build's
throughput (simulated seconds per wall second, us per simulation-step) and
their ratio. Not a test: compare figures from one run on one machine.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import shutil
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import mujoco.batch  # noqa: E402

from twin import dataset, plant  # noqa: E402


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="tools/bench_dataset.py", description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=200)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--nsim", type=int, default=256)
    args = parser.parse_args(argv)
    model = plant.build_model("pitch")
    batch = mujoco.batch.Batch(model, nsim=args.nsim, nthread=args.workers)
    ctrl = batch.bind("ctrl")
    steps = 20000
    t0 = time.perf_counter()
    for _ in range(steps):
        ctrl[:] = 0.0  # trivial controller over arrays
        batch.step()
    t_batch = time.perf_counter() - t0
    us_batch = t_batch / (steps * args.nsim) * 1e6
    print(f"mujoco.batch, nsim={args.nsim}, {args.workers} threads, trivial controller: {us_batch:.2f} us per simulation-step")
    out = Path(tempfile.mkdtemp()) / "ds"
    t0 = time.perf_counter()
    with contextlib.redirect_stdout(io.StringIO()):
        dataset.main(["--runs", str(args.runs), "--out", str(out), "--workers", str(args.workers)])
    t_ds = time.perf_counter() - t0
    sim_s = 20.0 * args.runs
    us_ds = t_ds / (sim_s * 10000) * 1e6
    print(f"twin.dataset, {args.runs} runs of 20 s, {args.workers} workers: {t_ds:.1f} s wall, "
          f"{sim_s / t_ds:.1f} simulated s per wall s, {us_ds:.2f} us per simulation-step")
    print(f"ratio dataset / batch per simulation-step = {us_ds / us_batch:.2f}")
    shutil.rmtree(out.parent, ignore_errors=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
