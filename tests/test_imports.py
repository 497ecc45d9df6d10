"""What the main command imports (nothing heavy that it does not use), and its CSV formatter.

`python -m twin.run --profile regular` is run whole, in a process of its own,
and asked afterwards which modules it had loaded. scipy.signal alone costs
0.8-2.5 s of import (scipy 1.17's array-API layer) against a 1.1 s run, so
the IMU's low-pass runs in twin/sensor/_iir.c; pyarrow stays, it formats the CSV files.
"""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from twin.sensor import iir
from twin.runfolder import csvio

HEAVY = ("scipy.signal", "scipy.stats", "scipy.interpolate", "scipy.optimize", "pandas", "rerun", "matplotlib")

PROBE = """
import json, runpy, sys
sys.argv = ["twin.run", "--profile", "regular", "--quiet", "--out", sys.argv[1]]
try:
    runpy.run_module("twin.run", run_name="__main__", alter_sys=True)
except SystemExit as e:
    assert not e.code, e.code
print(json.dumps(sorted(sys.modules)))
"""


@pytest.mark.slow
@pytest.mark.skipif(not iir.compiled(), reason="without a C compiler the IMU filters fall back on scipy.signal")
def test_main_command_imports_nothing_heavy(tmp_path):
    r = subprocess.run([sys.executable, "-c", PROBE, str(tmp_path / "run")], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    loaded = json.loads(r.stdout.splitlines()[-1])
    assert (tmp_path / "run" / "mav0" / "imu0" / "data.csv").is_file()
    heavy = [h for h in HEAVY if any(m == h or m.startswith(h + ".") for m in loaded)]
    assert heavy == [], f"python -m twin.run --profile regular imported {heavy}"
    assert "mujoco" in loaded and "twin.sensor.iir" in loaded  # the probe did run the command


def test_csv_cells_read_back_as_the_same_numbers():
    """The run folder's CSV formatting against Python's own float parser: every
    double round-trips, NaN is an empty cell, integers of any width print as
    integers, strided and non-float64 columns as their values."""
    rng = np.random.default_rng(3)
    x = np.concatenate([rng.standard_normal(500) * 10.0 ** rng.integers(-300, 300, 500),
                        [0.0, -0.0, 1e-310, np.finfo(float).max, np.nan, 0.1, 1 / 3]])
    columns = {"x": x, "every_other": np.arange(2 * len(x), dtype=float)[::2], "f32": np.clip(x, -1e30, 1e30).astype(np.float32),
               "i16": np.arange(len(x), dtype=np.int16) - 300, "i64": np.arange(len(x)) * 10**15}
    lines = csvio.format_columns(columns).decode().splitlines()
    assert lines[0] == "x,every_other,f32,i16,i64" and len(lines) == len(x) + 1
    cells = [line.split(",") for line in lines[1:]]
    for row, cell in enumerate(cells):
        for j, name in enumerate(columns):
            want = columns[name][row]
            if name.startswith("i"):
                assert cell[j] == str(int(want))
            elif np.isnan(want):
                assert cell[j] == ""
            else:
                got = float(cell[j])
                assert got == float(want) and np.signbit(got) == np.signbit(want), (name, row, cell[j])
