"""Damaged CSV and TOML inputs (issue 18): the readers answer InputError or the data, never anything else.

Bytes of real inputs (a profile CSV, a run folder's trace.csv, every shipped
parameter file) are flipped, overwritten, cut and spliced by hypothesis. A
reader either refuses the file with InputError (one line for the command
line) or returns what it holds; a row that the damage did not touch reads
back as it was. The raw capture file's own fuzz tests are in
tests/test_cap_framing.py.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from twin.sea import profile, ship, waves
from twin.rig import controller, encoder, plant
from twin.sensor import imu_config
from twin.runfolder import rundata
from twin.data import dataset
from twin import csvread
from twin.errors import InputError

REPO = Path(__file__).resolve().parent.parent
PARAMS = REPO / "assets" / "params"
FUZZ = settings(max_examples=150, deadline=None, database=None, suppress_health_check=[HealthCheck.function_scoped_fixture])

PROFILE_CSV = ("time_s,angle_rad\n" + "".join(f"{0.05 * i:.2f},{0.2 * np.sin(0.5 * i):.6f}\n" for i in range(60))).encode()


def damage():
    """A list of edits: (position as a fraction of the file, kind, byte)."""
    edit = st.tuples(st.floats(0, 1, exclude_max=True), st.sampled_from(["flip", "set", "cut", "insert"]), st.integers(0, 255))
    return st.lists(edit, min_size=1, max_size=6)


def damaged(blob: bytes, edits) -> tuple[bytes, set[int]]:
    """The bytes with the edits applied, and the original line numbers (0-based) they touched."""
    out = bytearray(blob)
    touched: set[int] = set()
    for where, kind, value in edits:
        if not out:
            break
        i = int(where * len(out))
        line = out[:i].count(b"\n")
        touched.update({line, line + 1})  # an edit to a newline joins two lines
        if kind == "flip":
            out[i] ^= 1 << (value % 8)
        elif kind == "set":
            out[i] = value
        elif kind == "cut":
            del out[i]
        else:
            out.insert(i, value)
    return bytes(out), touched


@FUZZ
@given(damage())
def test_a_damaged_profile_csv(tmp_path, edits):
    blob, touched = damaged(PROFILE_CSV, edits)
    path = tmp_path / "p.csv"
    path.write_bytes(blob)
    try:
        cols = csvread.read_columns(path, ("time_s", "angle_rad"))
    except InputError as e:
        assert "\n" not in str(e)
        return
    (tmp_path / "o.csv").write_bytes(PROFILE_CSV)
    original = csvread.read_columns(tmp_path / "o.csv", ("time_s", "angle_rad"))
    if len(cols["time_s"]) == len(original["time_s"]) and blob.count(b"\n") == PROFILE_CSV.count(b"\n"):
        rows = [r for r in range(len(original["time_s"])) if r + 1 not in touched]  # data row r is line r + 1
        for name in cols:
            np.testing.assert_array_equal(cols[name][rows], original[name][rows])
    try:
        profile.from_samples(cols["time_s"], cols["angle_rad"], source="p.csv")  # what a run does next
    except InputError:
        pass


@pytest.fixture(scope="module")
def trace_csv(tmp_path_factory) -> bytes:
    from twin.cli import run_main
    from twin.run import main

    out = tmp_path_factory.mktemp("run") / "r"
    assert run_main(main, ["--duration", "0.2", "--no-imu", "--quiet", "--out", str(out)]) == 0
    return (out / "trace.csv").read_bytes()


@FUZZ
@given(damage())
def test_a_damaged_trace_csv(tmp_path, trace_csv, edits):
    blob, _ = damaged(trace_csv, edits)
    path = tmp_path / "trace.csv"
    path.write_bytes(blob)
    try:
        rundata._read_named(path, rundata.TRACE_COLUMNS, required=("time_s",))
    except InputError as e:
        assert "\n" not in str(e)


LOADERS = {
    "motor": plant.load_motor,
    "mount": plant.load_mount,
    "encoder": encoder.load_encoder,
    "imu": imu_config.load_imu,
    "waves": waves.load_waves,
    "ship": lambda p: ship.load_ship("pitch", p),
    "controller": lambda p: (controller.load_controller(p, None, command_limit=1.0), controller.load_schedule(p)),
    "gains": lambda p: controller.load_controller(None, p, command_limit=1.0),
    "dataset": dataset.load_config,
}


@pytest.mark.parametrize("name", sorted(LOADERS))
def test_a_damaged_parameter_file(tmp_path, name):
    text = (PARAMS / f"{name}.toml").read_bytes()
    LOADERS[name](PARAMS / f"{name}.toml")  # the shipped file loads

    @FUZZ
    @given(damage())
    def check(edits):
        blob, _ = damaged(text, edits)
        path = tmp_path / f"{name}.toml"
        path.write_bytes(blob)
        try:
            LOADERS[name](path)
        except InputError as e:
            assert "\n" not in str(e)

    check()
