"""`python -m twin.profile` as a user runs it: outputs, and one clear line for bad input."""

import json
import subprocess
import sys

import numpy as np
import pytest


def run(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "twin.profile", *args], capture_output=True, text=True, cwd=cwd)


@pytest.mark.slow
def test_writes_table_metadata_and_plot(tmp_path):
    out, png = tmp_path / "p.csv", tmp_path / "p.png"
    r = run("--wave", "irregular", "--axis", "roll", "--seed", "3", "--duration", "5", "--out", str(out), "--plot", str(png))
    assert r.returncode == 0, r.stderr
    assert str(out) in r.stdout
    header = out.read_text().splitlines()[0]
    assert header == "time_s,angle_rad,rate_rad_s,accel_rad_s2,heave_m,heave_rate_m_s,heave_accel_m_s2"
    data = np.loadtxt(out, delimiter=",", skiprows=1)
    assert data.shape == (501, 7)
    meta = json.loads(out.with_suffix(".json").read_text())
    assert meta["axis"] == "roll" and meta["seed"] == 3 and meta["irregular"]["spectrum"] == "jonswap"
    assert len(meta["components"]["phase_rad"]) == 50
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_same_seed_same_bytes(tmp_path):
    a, b = tmp_path / "a.csv", tmp_path / "b.csv"
    for f in (a, b):
        assert run("--wave", "irregular", "--seed", "11", "--duration", "3", "--out", str(f)).returncode == 0
    assert a.read_bytes() == b.read_bytes()


@pytest.mark.slow
def test_user_csv_is_resampled(tmp_path):
    src = tmp_path / "ship_log.csv"
    t = np.arange(0, 5, 0.04)  # a 25 Hz log
    src.write_text("time_s,angle_rad\n" + "\n".join(f"{x:.3f},{0.1 * np.sin(x):.6f}" for x in t) + "\n")
    out = tmp_path / "p.csv"
    r = run("--input", str(src), "--out", str(out))
    assert r.returncode == 0, r.stderr
    data = np.loadtxt(out, delimiter=",", skiprows=1)
    assert data[1, 0] == pytest.approx(0.01)
    np.testing.assert_allclose(data[:, 1], 0.1 * np.sin(data[:, 0]), atol=1e-5)


BAD = {
    "missing column": ("time_s,angle\n0,0\n1,0\n", "missing column 'angle_rad'"),
    "non-numeric": ("time_s,angle_rad\n0,0\n1,abc\n", "line 3: column 'angle_rad' is not a number: 'abc'"),
    "non-finite": ("time_s,angle_rad\n0,0\n1,nan\n2,0\n", "non-finite value"),
    "not increasing": ("time_s,angle_rad\n0,0\n1,0\n0.5,0\n", "not strictly increasing"),
    "too fast": ("time_s,angle_rad\n" + "".join(f"{i * 0.1:.1f},{2.0 * i:.1f}\n" for i in range(20)), "rate reaches 20 rad/s"),
    "too jerky": (
        "time_s,angle_rad\n" + "".join(f"{i * 0.01:.2f},{0.5 * (-1) ** i:.1f}\n" for i in range(40)),
        "rad/s",
    ),
    "empty": ("", "empty file"),
}


@pytest.mark.slow
@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_input_gives_one_line_and_exit_2(tmp_path, case):
    text, message = BAD[case]
    src = tmp_path / "in.csv"
    src.write_text(text)
    out = tmp_path / "out.csv"
    r = run("--input", str(src), "--out", str(out))
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], r.stderr
    assert "Traceback" not in r.stderr
    assert not out.exists() and not list(tmp_path.glob(".out*"))


@pytest.mark.parametrize(
    "args,message",
    [
        (["--wave", "choppy"], "unknown wave 'choppy'"),
        (["--axis", "yaw"], "unknown axis 'yaw'"),
        (["--duration", "-2"], "duration must be a positive"),
        (["--input", "/nonexistent.csv"], "no such file"),
        (["--spectrum", "bretschneider", "--wave", "irregular"], "unknown spectrum 'bretschneider'"),
    ],
)
def test_bad_arguments(tmp_path, args, message):
    out = tmp_path / "out.csv"
    r = run(*args, "--out", str(out))
    assert r.returncode == 2 and message in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert not out.exists()
