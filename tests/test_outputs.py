"""The one output contract (twin/output.py): what the project wrote is recorded, and only that is ever replaced.

The manifests are checked against hashlib's SHA-256 of the files on disk; the
user's things are compared byte for byte before and after. Races and kills run
real processes.
"""

from __future__ import annotations

import hashlib
import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from _census import snapshot
from twin import output
from twin.errors import InputError

MANIFEST = ".twin-manifest.json"




def manifest(folder: Path) -> dict[str, str]:
    data = json.loads((folder / MANIFEST).read_text())
    assert data["format"] == "twin-manifest 1"
    return data["files"]


def write_folder(path: Path, files: dict[str, bytes]) -> None:
    with output.atomic_dir(path) as tmp:
        for name, data in files.items():
            (tmp / name).parent.mkdir(parents=True, exist_ok=True)
            (tmp / name).write_bytes(data)


def test_a_folder_carries_the_hashes_of_its_files(tmp_path):
    write_folder(tmp_path / "out", {"a.csv": b"1,2\n", "sub/b.bin": bytes(range(256))})
    assert manifest(tmp_path / "out") == {"a.csv": hashlib.sha256(b"1,2\n").hexdigest(),
                                          "sub/b.bin": hashlib.sha256(bytes(range(256))).hexdigest()}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]  # no lock, no temporary left


def test_the_project_s_own_folder_is_replaced(tmp_path):
    write_folder(tmp_path / "out", {"a.csv": b"old\n", "gone.txt": b"x"})
    write_folder(tmp_path / "out", {"a.csv": b"new\n"})
    assert snapshot(tmp_path / "out").keys() == {"a.csv", MANIFEST} and (tmp_path / "out" / "a.csv").read_bytes() == b"new\n"


@pytest.mark.parametrize("spoil", ["user_file", "changed", "no_manifest", "bad_manifest", "foreign_manifest", "user_subfolder",
                                   "link_inside"])
def test_a_folder_with_anything_not_recorded_is_refused_before_any_work(tmp_path, spoil):
    out = tmp_path / "out"
    write_folder(out, {"a.csv": b"1\n", "sub/b.csv": b"2\n"})
    if spoil == "user_file":
        (out / "notebook.ipynb").write_text("{}")
    elif spoil == "changed":
        (out / "sub" / "b.csv").write_bytes(b"2, edited by the user\n")
    elif spoil == "no_manifest":
        (out / MANIFEST).unlink()
    elif spoil == "bad_manifest":
        (out / MANIFEST).write_text("{not json")
    elif spoil == "foreign_manifest":
        (out / MANIFEST).write_text(json.dumps({"files": {"a.csv": "0" * 64}}))
    elif spoil == "user_subfolder":
        (out / "mine").mkdir()
        (out / "mine" / "notes.txt").write_text("mine\n")
    elif spoil == "link_inside":
        (out / "elsewhere").symlink_to(tmp_path)
    before = snapshot(tmp_path)
    with pytest.raises(InputError, match=r"holds what twin did not write \(.*\); it is never replaced"):
        with output.atomic_dir(out) as tmp:
            raise AssertionError("the work began")  # pragma: no cover
    assert snapshot(tmp_path) == before


@pytest.mark.parametrize("what", ["file", "link", "cwd"])
def test_a_file_a_link_or_the_current_folder_is_never_a_folder_output(tmp_path, what, monkeypatch):
    target = tmp_path / "t"
    if what == "file":
        target.write_text("the user's\n")
    elif what == "link":
        (tmp_path / "d").mkdir()
        target.symlink_to(tmp_path / "d")
    else:
        target.mkdir()
        monkeypatch.chdir(target)
    before = snapshot(tmp_path)
    with pytest.raises(InputError, match="never replaced"):
        output.claim_folder(target if what != "cwd" else Path("."))
    assert snapshot(tmp_path) == before


def test_an_empty_folder_is_taken(tmp_path):
    (tmp_path / "out").mkdir()
    write_folder(tmp_path / "out", {"a.csv": b"1\n"})
    assert (tmp_path / "out" / "a.csv").read_bytes() == b"1\n"


def test_a_folder_of_the_project_s_folders_is_the_project_s(tmp_path):
    """A paper's folder holds run folders with manifests of their own; each file is judged by its nearest one."""
    with output.atomic_dir(tmp_path / "paper") as tmp:
        (tmp / "README.md").write_text("figures\n")
        write_folder(tmp / "runs" / "r1", {"trace.csv": b"t\n"})
    assert manifest(tmp_path / "paper") == {"README.md": hashlib.sha256(b"figures\n").hexdigest()}
    assert manifest(tmp_path / "paper" / "runs" / "r1") == {"trace.csv": hashlib.sha256(b"t\n").hexdigest()}
    output.claim_folder(tmp_path / "paper")
    output.release_claims()
    (tmp_path / "paper" / "runs" / "r1" / "trace.csv").write_text("edited\n")
    with pytest.raises(InputError, match=r"runs/r1/trace\.csv: changed since twin wrote it"):
        output.claim_folder(tmp_path / "paper")


def test_a_single_file_is_recorded_beside_it_and_only_its_own_bytes_replaced(tmp_path):
    with output.atomic_file(tmp_path / "x.mcap", "wb") as f:
        f.write(b"first")
    assert manifest(tmp_path) == {"x.mcap": hashlib.sha256(b"first").hexdigest()}
    with output.atomic_file(tmp_path / "x.mcap", "wb") as f:  # a rerun regenerates it
        f.write(b"second")
    assert manifest(tmp_path) == {"x.mcap": hashlib.sha256(b"second").hexdigest()}
    (tmp_path / "x.mcap").write_bytes(b"edited by the user")
    (tmp_path / "y.png").write_bytes(b"the user's figure")
    before = snapshot(tmp_path)
    for name, why in (("x.mcap", "has changed since twin wrote it"), ("y.png", "twin did not write it")):
        with pytest.raises(InputError, match=why):
            output.claim_file(tmp_path / name)
    assert snapshot(tmp_path) == before


def test_a_file_put_into_a_run_folder_keeps_the_folder_the_project_s(tmp_path):
    """identify beside a trace: its files join the run folder's manifest, so a rerun may still replace the folder."""
    run = tmp_path / "run"
    write_folder(run, {"trace.csv": b"t\n"})
    with output.atomic_file(run / "identify.json") as f:
        f.write("{}\n")
    assert set(manifest(run)) == {"trace.csv", "identify.json"}
    write_folder(run, {"trace.csv": b"t2\n"})
    assert sorted(p.name for p in run.iterdir()) == [MANIFEST, "trace.csv"]


def test_a_folder_with_a_manifest_not_ours_takes_no_record(tmp_path):
    (tmp_path / MANIFEST).write_text("the user's own file of that name\n")
    before = snapshot(tmp_path)
    with pytest.raises(InputError, match="is not twin's"):
        output.claim_file(tmp_path / "new.png")
    assert snapshot(tmp_path) == before


def test_an_error_in_the_work_leaves_nothing(tmp_path):
    write_folder(tmp_path / "out", {"a.csv": b"1\n"})
    before = snapshot(tmp_path)
    with pytest.raises(RuntimeError):
        with output.atomic_dir(tmp_path / "out") as tmp:
            (tmp / "a.csv").write_text("half")
            raise RuntimeError("the run failed")
    with pytest.raises(RuntimeError):
        with output.atomic_file(tmp_path / "f.txt") as f:
            f.write("half")
            raise RuntimeError("the run failed")
    assert snapshot(tmp_path) == before


_HOLD = """
import sys, time
from pathlib import Path
from twin import output
kind, path = sys.argv[1], Path(sys.argv[2])
try:
    cm = output.atomic_dir(path) if kind == "folder" else output.atomic_file(path)
    with cm as target:
        print("writing", flush=True)
        time.sleep(float(sys.argv[3]))
        (target / "a.txt").write_text("done\\n") if kind == "folder" else target.write("done\\n")
    print("wrote", flush=True)
except Exception as e:
    print(f"refused: {e}", flush=True)
"""


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["folder", "file"])
def test_two_writers_of_one_new_output_exactly_one_writes(tmp_path, kind):
    procs = [subprocess.Popen([sys.executable, "-c", _HOLD, kind, str(tmp_path / "out"), "1.0"], stdout=subprocess.PIPE,
                              text=True) for _ in range(2)]
    said = sorted(p.communicate(timeout=60)[0].strip().splitlines()[-1].split(":")[0] for p in procs)
    assert said == ["refused", "wrote"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ([MANIFEST] if kind == "file" else []) + ["out"]


def test_a_killed_writer_s_leftovers_are_removed_by_the_next_writer(tmp_path):
    for kind in ("folder", "file"):
        p = subprocess.Popen([sys.executable, "-c", _HOLD, kind, str(tmp_path / kind), "60"], stdout=subprocess.PIPE, text=True)
        assert p.stdout.readline().strip() == "writing"
        p.kill()
        p.wait()
        left = sorted(x.name for x in tmp_path.iterdir() if x.name.startswith(f".{kind}."))
        assert f".{kind}.lock" in left and any(n.startswith(f".{kind}.{p.pid}.") for n in left), left
        r = subprocess.run([sys.executable, "-c", _HOLD, kind, str(tmp_path / kind), "0"], capture_output=True, text=True)
        assert r.stdout.strip().endswith("wrote"), r.stdout + r.stderr
        assert not [x.name for x in tmp_path.iterdir() if x.name.startswith(f".{kind}.")]


def test_sigterm_ends_a_command_like_ctrl_c(tmp_path):
    """One line, exit 143, its lock and its temporary folder gone, nothing that looks finished."""
    p = subprocess.Popen([sys.executable, "-m", "twin.run", "--profile", "regular", "--duration", "600", "--stream",
                          "--out", "r"], cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 60
    while not any(x.name.endswith(".partial") for x in tmp_path.iterdir()):
        assert time.monotonic() < deadline and p.poll() is None
        time.sleep(0.05)
    p.send_signal(signal.SIGTERM)
    _, err = p.communicate(timeout=60)
    assert p.returncode == 143
    assert err.strip().splitlines()[-1] == "terminated; nothing was written" and "Traceback" not in err
    assert list(tmp_path.iterdir()) == []


def test_a_file_named_like_a_dead_writers_leftover_inside_a_folder_is_judged_not_removed(tmp_path):
    """Inside a folder being judged, `.x.PID.tmp` of a process that is gone may be the user's: it is refused, kept."""
    folder = tmp_path / "out"
    folder.mkdir()
    (folder / ".notes.999999999.draft.tmp").write_text("mine")
    with pytest.raises(InputError, match="no .twin-manifest.json lists it"):
        output.claim_folder(folder)
    assert (folder / ".notes.999999999.draft.tmp").read_text() == "mine"
