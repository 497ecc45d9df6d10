"""Nothing of the user's is ever replaced by an output (issue 18, item 1; issue 28).

Every command that writes a folder (`--out`) replaces only a folder whose
files are all as the project's manifests list them (twin/output.py); anything
else is refused with one line and exit 2 before any work starts, and is left
byte for byte as it was. tests/test_outputs.py tests the rule itself, and
tools/bad_input_census.py runs every command that writes against it.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
import _census
from _census import snapshot

REPO = Path(__file__).resolve().parent.parent




def run(args: list[str], cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, *args], capture_output=True, text=True, cwd=cwd, timeout=300)


def refused(r: subprocess.CompletedProcess) -> str:
    assert r.returncode == 2, (r.returncode, r.stdout, r.stderr)
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in r.stderr, r.stderr
    assert "never replaced" in lines[0], lines[0]
    return lines[0]


@pytest.fixture
def users_things(tmp_path):
    """What a user keeps where an --out may point: a folder of runs and notes, a file, a link, a foreign meta.json."""
    runs = tmp_path / "runs"
    (runs / "mine").mkdir(parents=True)
    (runs / "notes.txt").write_text("calibration notes, not a twin output\n")
    (runs / "mine" / "data.bin").write_bytes(bytes(range(256)))
    (tmp_path / "report.pdf").write_bytes(b"%PDF-1.7 the user's\n")
    (tmp_path / "elsewhere").mkdir()
    (tmp_path / "elsewhere" / "keep.txt").write_text("linked to\n")
    (tmp_path / "link").symlink_to(tmp_path / "elsewhere")
    (tmp_path / "theirs").mkdir()
    (tmp_path / "theirs" / "meta.json").write_text(json.dumps({"source": "another tool"}))
    return tmp_path


@pytest.mark.parametrize("target", ["runs", "report.pdf", "link", "theirs", "."])
def test_twin_run_refuses_to_replace_what_it_did_not_write(users_things, target):
    before = snapshot(users_things)
    r = run(["-m", "twin.run", "--profile", "regular", "--duration", "0.5", "--quiet", "--out", target], users_things)
    refused(r)
    assert "wrote" not in r.stdout  # refused before the run, not after it
    assert snapshot(users_things) == before


@pytest.mark.slow
def test_twin_run_replaces_its_own_run_folder(tmp_path):
    """Rerunning the same command keeps working: a run folder's meta.json says the twin wrote it."""
    args = ["-m", "twin.run", "--profile", "regular", "--duration", "0.5", "--quiet", "--out", "r"]
    assert run(args, tmp_path).returncode == 0
    first = snapshot(tmp_path / "r")
    r = run(args[:-1] + ["r"], tmp_path)
    assert r.returncode == 0, r.stderr
    assert snapshot(tmp_path / "r").keys() == first.keys()
    assert not any(p.name.startswith(".") for p in tmp_path.iterdir())  # nothing left aside


@pytest.mark.slow
def test_compare_refuses_a_users_folder_and_replaces_its_own_report(tmp_path, users_things):
    runs = [["-m", "twin.run", "--profile", "regular", "--duration", "3", "--quiet", "--out", d] for d in ("a", "b")]
    for args in runs:
        assert run(args, tmp_path).returncode == 0
    before = snapshot(users_things / "runs")
    compare = ["-m", "twin.compare", str(tmp_path / "a"), str(tmp_path / "b"), "--out"]
    refused(run(compare + [str(users_things / "runs")], tmp_path))
    assert snapshot(users_things / "runs") == before
    assert run(compare + ["cmp"], tmp_path).returncode in (0, 1)  # PASS or FAIL, a report either way
    assert (tmp_path / "cmp" / "metrics.json").is_file()
    again = run(compare + ["cmp"], tmp_path)
    assert again.returncode in (0, 1), again.stderr
    # an input is never the output
    r = run(compare + ["a"], tmp_path)
    assert r.returncode == 2 and "which this command reads" in r.stderr and (tmp_path / "a" / "trace.csv").is_file()


@pytest.mark.slow
def test_calibrate_refuses_a_users_folder_before_fitting(users_things):
    before = snapshot(users_things)
    r = run(["-m", "twin.calibrate", "--out", "runs", "--chirp", "no/such/run"], users_things)
    refused(r)
    assert snapshot(users_things) == before


def test_capture_refuses_a_users_folder_before_opening_the_port(users_things):
    before = snapshot(users_things)
    r = run(["-m", "twin.capture", "--port", "/dev/no-such-port", "--out", "runs", "--duration", "1"], users_things)
    refused(r)
    assert snapshot(users_things) == before


def _wait_for(predicate, timeout_s=60.0):
    import time

    deadline = time.time() + timeout_s
    while not predicate() and time.time() < deadline:
        time.sleep(0.02)
    assert predicate()


@pytest.mark.slow
def test_a_second_writer_of_one_out_is_refused_and_the_first_completes(tmp_path):
    """Issue 18, item 4: two twin.run into one --out; one is refused at once, the other's result stands."""
    first = subprocess.Popen([sys.executable, "-m", "twin.run", "--profile", "regular", "--duration", "60", "--quiet",
                              "--out", "r", "--stream"], cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    _wait_for(lambda: (tmp_path / ".r.lock").exists())
    second = run(["-m", "twin.run", "--profile", "regular", "--duration", "0.5", "--quiet", "--out", "r"], tmp_path)
    out, err = first.communicate(timeout=300)
    assert first.returncode == 0, err
    assert second.returncode == 2 and "another command" in second.stderr and len(second.stderr.strip().splitlines()) == 1
    assert json.loads((tmp_path / "r" / "meta.json").read_text())["duration_s"] == 60.0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r"]  # lock released, nothing aside


@pytest.mark.slow
def test_racing_writers_never_raise_and_one_result_stands(tmp_path):
    procs = [subprocess.Popen([sys.executable, "-m", "twin.run", "--profile", "regular", "--duration", "2", "--quiet",
                               "--out", "r", "--seed", str(i)], cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                              text=True) for i in range(4)]
    results = [(p.wait(timeout=300), p.stderr.read()) for p in procs]
    assert all(code in (0, 2) and "Traceback" not in err for code, err in results), results
    assert any(code == 0 for code, _ in results)
    assert json.loads((tmp_path / "r" / "meta.json").read_text())["seed"] in range(4)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r"]


@pytest.mark.slow
def test_a_killed_writers_lock_and_partial_folder_are_cleaned_by_the_next(tmp_path):
    """Issue 18, item 13: a SIGKILLed streamed run leaves its lock and its partial folder; the next run of
    that --out takes the lock over and removes the folder, since its writer is gone."""
    killed = subprocess.Popen([sys.executable, "-m", "twin.run", "--profile", "regular", "--duration", "600", "--quiet",
                               "--out", "r", "--stream"], cwd=tmp_path, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    _wait_for(lambda: any(p.name.endswith(".partial") for p in tmp_path.iterdir()))
    killed.kill()
    killed.wait()
    left = sorted(p.name for p in tmp_path.iterdir())
    assert ".r.lock" in left and any(n.startswith(f".r.{killed.pid}.") for n in left)
    r = run(["-m", "twin.run", "--profile", "regular", "--duration", "0.5", "--quiet", "--out", "r"], tmp_path)
    assert r.returncode == 0, r.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r"]


@pytest.mark.parametrize("out", ["report.pdf/run", "report.pdf/deeper/run"])
def test_an_out_under_a_file_is_refused_before_the_run(users_things, out):
    before = snapshot(users_things)
    r = run(["-m", "twin.run", "--profile", "regular", "--duration", "0.5", "--quiet", "--out", out], users_things)
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.stderr, r.stderr
    assert "wrote" not in r.stdout
    assert snapshot(users_things) == before


@pytest.mark.slow
def test_a_rerun_onto_its_own_outputs_needs_no_flag(tmp_path):
    """Issue 28: each command that wrote an output replaces it on a rerun; files added beside a trace keep the run
    folder the project's, so twin.run replaces it whole afterwards."""
    steps = [
        ["-m", "twin.run", "--profile", "regular", "--duration", "2", "--quiet", "--out", "r"],
        ["-m", "twin.identify", "r", "--no-plot"],
        ["-m", "twin.export", "r", "--to", "mcap"],
        ["-m", "twin.profile", "--out", "p.csv"],
        ["-m", "twin.plot_tracking", "r", "--out", "f.png"],
        ["-m", "twin.run", "--profile", "static", "--duration", "60", "--quiet", "--out", "s"],
        ["-m", "twin.allan", "s", "--no-plot"],
    ]
    for _ in range(2):
        for args in steps:
            r = run(args, tmp_path)
            assert r.returncode == 0, (args, r.stderr)
    assert (tmp_path / "r" / "identify.json").is_file() and (tmp_path / "s" / "allan" / "allan.csv").is_file()
    r = run(steps[0], tmp_path)
    assert r.returncode == 0, r.stderr
    assert not (tmp_path / "r" / "identify.json").exists()  # the project's own file, replaced with its folder
    assert not [p.name for p in tmp_path.rglob(".*") if p.name != ".twin-manifest.json"]  # no lock or temporary left


@pytest.mark.slow
@pytest.mark.parametrize("case", _census.cases(28), ids=lambda c: c[0][3:])
def test_every_command_that_writes_leaves_the_users_files_as_they_were(case):
    """Issue 28's census cases (tools/bad_input_census.py): a place holding files named like the command's outputs
    plus one of the user's is left byte for byte; two copies racing for one new output: one writes, one is refused."""
    name, setup, argv, *expect = case
    assert _census.census.outcome(REPO, setup, argv, *expect, limit_s=240) == "refused", name
