"""Importing logs recorded by other means (CSV with a column mapping, MATLAB .mat) into run folders."""

import json

import numpy as np
import pytest
import scipy.io

from twin.sensor import imu_config
from twin import import_log as import_log_command
from twin.hardware import import_log
from twin.cli import run_main
from twin.runfolder.runs import TRACE_COLUMNS


@pytest.fixture
def log():
    rng = np.random.default_rng(42)
    t = np.arange(0, 2.0, 0.001)
    return {"t": t, "theta": 0.2 * np.sin(2 * np.pi * t), "u": 0.3 * np.cos(2 * np.pi * t),
            "counts": rng.integers(-200, 200, size=(len(t), 6))}


def read_trace(run):
    return np.genfromtxt(run / "trace.csv", delimiter=",", names=True)


def test_csv_with_mapping_and_scales(tmp_path, log):
    path = tmp_path / "rig.csv"
    with path.open("w") as f:
        f.write("time_ms,angle_deg,u,step\n")
        for i, (t, a, u) in enumerate(zip(log["t"], log["theta"], log["u"])):
            f.write(f"{float(t * 1000)!r},{float(np.degrees(a))!r},{float(u)!r},{i // 10 if i % 7 else ''}\n")
    out = tmp_path / "run"
    argv = [str(path), "--out", str(out), "--map", "time_s=time_ms", "--scale", "time_s=0.001", "--map",
            "encoder_rad=angle_deg", "--scale", f"encoder_rad={np.pi / 180!r}", "--map", "step_index=step", "--map", "command=u"]
    assert import_log_command.main(argv) == 0
    tr = read_trace(out)
    assert tuple(tr.dtype.names) == TRACE_COLUMNS
    np.testing.assert_allclose(tr["time_s"], log["t"], atol=1e-12)
    np.testing.assert_allclose(tr["encoder_rad"], log["theta"], atol=1e-12)
    np.testing.assert_allclose(tr["command"], log["u"])
    assert np.isnan(tr["step_index"][0]) and tr["step_index"][1] == 0 and np.all(np.isnan(tr["angle_rad"]))
    meta = json.loads((out / "meta.json").read_text())
    assert meta["source"] == "hardware" and meta["imported_from"]["format"] == "csv"
    assert meta["imported_from"]["mapping"]["time_s"] == "time_ms" and meta["trace_rate_hz"] == pytest.approx(1000)
    assert not (out / "mav0").exists() and not (out / "profile.csv").exists()


def test_mat_struct_matrix_columns_and_imu_counts(tmp_path, log):
    path = tmp_path / "rig.mat"
    data = np.column_stack([log["t"], log["theta"], log["u"]])
    scipy.io.savemat(path, {"rig": {"data": data, "imu": {"raw": log["counts"]}}, "t": log["t"]})
    out = tmp_path / "run"
    names = ("gyro_x", "gyro_y", "gyro_z", "accel_x", "accel_y", "accel_z")
    argv = [str(path), "--out", str(out), "--map", "time_s=t", "--map", "encoder_rad=rig.data(:,2)",
            "--map", "command=rig.data(:,3)", "--profile", "regular", "--profile-duration", "2"]
    argv += [x for i, n in enumerate(names) for x in ("--map", f"{n}_count=rig.imu.raw(:,{i + 1})")]
    assert import_log_command.main(argv) == 0
    tr = read_trace(out)
    np.testing.assert_allclose(tr["encoder_rad"], log["theta"])
    raw = np.loadtxt(out / "mav0/imu0/raw.csv", delimiter=",", skiprows=1)
    np.testing.assert_array_equal(raw[:, 1:], log["counts"])
    si = np.loadtxt(out / "mav0/imu0/data.csv", delimiter=",", skiprows=1)
    np.testing.assert_allclose(si[:, 1:], imu_config.counts_to_si(log["counts"], imu_config.load_imu()))
    assert (out / "mav0/imu0/sensor.yaml").exists() and len(np.loadtxt(out / "profile.csv", delimiter=",", skiprows=1)) == 201


def test_identity_mapping_and_list(tmp_path, capsys):
    path = tmp_path / "rig.csv"
    path.write_text("time_s,encoder_rad,command\n0,0.1,0\n0.01,0.2,1\n0.02,0.3,\n")
    assert import_log_command.main([str(path), "--list"]) == 0
    assert "encoder_rad" in capsys.readouterr().out
    assert import_log_command.main([str(path), "--out", str(tmp_path / "r"), "--zero-time"]) == 0
    tr = read_trace(tmp_path / "r")
    np.testing.assert_allclose(tr["encoder_rad"], [0.1, 0.2, 0.3])
    assert np.isnan(tr["command"][2])


@pytest.mark.parametrize("content, args, message", [
    ("a,b\n0,1\n1,2\n", [], "no time column: map one with --map time_s=SOURCE"),
    ("a,b\n0,1\n1,2\n", ["--map", "time_s=c"], "no column 'c' (header has: a, b)"),
    ("a,b\n0,1\n1,x\n", ["--map", "time_s=a", "--map", "command=b"], "line 3: column 'b' is not a number: 'x'"),
    ("a,b\n0,1\n0,2\n", ["--map", "time_s=a"], "not strictly increasing at row 2"),
    ("a,b\n0,1\n1,2\n", ["--map", "time_s=a", "--map", "speed=b"], "unknown target 'speed'"),
    ("a,b\n0,1\n1,2\n", ["--map", "time_s=a", "--map", "gyro_x_count=b"], "IMU channels need all six"),
    ("a,b\n0,1\n1,2\n", ["--map", "time_s"], "expected TARGET=VALUE"),
])
def test_bad_csv_input_one_line(tmp_path, capsys, content, args, message):
    path = tmp_path / "rig.csv"
    path.write_text(content)
    assert run_main(import_log_command.main, [str(path), "--out", str(tmp_path / "r"), *args]) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "r").exists()


def test_bad_mat_input(tmp_path, capsys):
    path = tmp_path / "rig.mat"
    scipy.io.savemat(path, {"m": np.zeros((10, 3)), "s": {"t": np.arange(10.0)}})
    for args, message in ((["--map", "time_s=m"], "has shape (10, 3): pick a column with m(:,K)"),
                          (["--map", "time_s=m(:,4)"], "no column 4"),
                          (["--map", "time_s=s.x"], "no variable 's.x' (s has: t)"),
                          (["--map", "time_s=m[1]"], "use name, struct.field or name(:,K)")):
        assert run_main(import_log_command.main, [str(path), "--out", str(tmp_path / "r"), *args]) == 2
        assert message in capsys.readouterr().err
    # A v7.3 file's header (HDF5 behind a 128-byte MATLAB header, version 0x0200).
    (tmp_path / "v73.mat").write_bytes(b"MATLAB 7.3 MAT-file".ljust(116) + bytes(8) + b"\x00\x02IM" + bytes(512))
    assert run_main(import_log_command.main, [str(tmp_path / "v73.mat"), "--out", str(tmp_path / "r")]) == 2
    assert "MATLAB v7.3 (HDF5) file" in capsys.readouterr().err
    assert not (tmp_path / "r").exists()
