"""How closely a capture can measure the device's clock, from the lateness the test observes.

twin.hardware.capture.estimate_drift_ppm fits a line through the earliest arrival in
each of DRIFT_WINDOWS windows. The virtual device records when its own clock
released each telemetry frame (the `due_s` column of --record), so the test
knows every frame's lateness L = arrival - due (up to one constant offset
between the host's two clocks): the device falling behind on a loaded
machine, the pty, the capture's own scheduling. The true device clock is a
line; every point the estimator picks sits above it by a lateness between
the smallest of all and the smallest of its window plus the line's rise over
one window. The median of pairwise slopes (Theil-Sen) can then err by at most
that spread over the distance that more than half of the pairs span, which
is the bound returned: a claim that holds on a quiet and on a loaded machine,
and is tight when the host is quiet.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np


from twin.hardware import linkstats


def drift_bound_ppm(run: Path, record: Path, true_drift_ppm: float) -> float:
    """The largest error estimate_drift_ppm can make on this capture, in ppm."""
    with open(run / "telemetry.csv", newline="") as f:
        arrival_s = {int(r["tick"]): int(r["host_time_ns"]) / 1e9 for r in csv.DictReader(f)}
    with open(record, newline="") as f:
        due_s = {int(r["tick"]): float(r["due_s"]) for r in csv.DictReader(f) if r["due_s"] and r["fault"] == "none"}
    ticks = sorted(set(arrival_s) & set(due_s))
    assert len(ticks) > 2 * linkstats.DRIFT_WINDOWS, "too few frames captured to bound the drift"
    host = np.array([arrival_s[k] for k in ticks])
    late = host - np.array([due_s[k] for k in ticks])
    edges = np.linspace(host[0], host[-1], linkstats.DRIFT_WINDOWS + 1)
    width = edges[1] - edges[0]
    floors = [late[(host >= lo) & (host <= hi)].min() for lo, hi in zip(edges[:-1], edges[1:]) if ((host >= lo) & (host <= hi)).any()]
    spread = max(floors) - late.min() + abs(true_drift_ppm) * 1e-6 * width
    centres = (edges[:-1] + edges[1:]) / 2
    i, j = np.triu_indices(len(centres), k=1)
    reach = np.quantile(np.abs(centres[j] - centres[i]), 0.45) - width  # spanned by more than half of the pairs
    return float(spread / reach * 1e6)
