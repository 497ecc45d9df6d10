"""A MuJoCo installation that cannot work is one line when twin is imported (twin/install_check.py).

The broken layouts are made in a temporary site folder, as pip leaves them
(measured with mujoco 3.3.7, mujoco 4.2.0 and mujoco-core 4.2.0: the folder
names, and mujoco 4.2.0's RECORD listing mujoco/__init__.py), and put first on
PYTHONPATH for a subprocess: the test venv is never touched.
"""

import os
import re
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from twin import install_check

REPO = Path(__file__).resolve().parent.parent
CORE_FILES = ["mujoco/__init__.py", "mujoco/_structs.py", "mujoco/libmujoco.so.4.2.0"]


def _site(tmp_path: Path, *, core: str | None = "4.2.0", meta: str | None = None, lost: tuple[str, ...] = ()) -> Path:
    """A site-packages folder holding one mujoco/ and the dist-info records of `core` (mujoco-core) and `meta`."""
    site = tmp_path / "site"
    (site / "mujoco").mkdir(parents=True)
    for name in CORE_FILES:
        if name not in lost:
            (site / name).write_text("raise ImportError('the fake mujoco of tests/test_install_check.py')\n"
                                     if name.endswith("__init__.py") else "")
    if core is not None:
        info = site / f"mujoco_core-{core}.dist-info"
        info.mkdir()
        (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: mujoco-core\nVersion: {core}\n")
        (info / "RECORD").write_text("".join(f"{n},sha256=x,1\n" for n in CORE_FILES) +
                                     f"mujoco_core-{core}.dist-info/RECORD,,\n")
    if meta is not None:
        info = site / f"mujoco-{meta}.dist-info"
        info.mkdir()
        (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: mujoco\nVersion: {meta}\n")
    return site


def test_the_requirement_is_pyproject_s():
    deps = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["dependencies"]
    assert install_check.MUJOCO_REQUIREMENT in deps
    assert install_check.MUJOCO_REQUIREMENT.startswith("mujoco-core>=") and f"<{install_check.MUJOCO_MAJOR + 1}" in \
        install_check.MUJOCO_REQUIREMENT


def test_this_environment_passes():
    assert install_check.problem() is None


def test_a_complete_mujoco_core_passes(tmp_path):
    assert install_check.problem([str(_site(tmp_path))]) is None
    assert install_check.problem([str(_site(tmp_path / "b", meta="4.2.0"))]) is None  # the metapackage of its version


@pytest.mark.parametrize("layout, expected", [
    (dict(meta="3.3.7"), r"mujoco 3\.3\.7 and mujoco-core 4\.2\.0 are unpacked into the one folder .*mujoco, which breaks both; "
                         r"keep mujoco 3\.3\.7 in another virtual environment.*pip uninstall -y mujoco mujoco-core, "
                         r"then pip install 'mujoco-core>=4\.0\.1,<5'$"),
    (dict(core=None, meta="3.3.7"), r"twin needs mujoco-core 4 but .*mujoco is mujoco 3\.3\.7's"),
    (dict(core="5.0.0"), r"twin needs mujoco-core 4, found mujoco-core 5\.0\.0; repair: pip install"),
    (dict(lost=("mujoco/__init__.py",)), r"mujoco-core 4\.2\.0 has lost files \(mujoco/__init__\.py missing from .*"
                                         r"pip install --force-reinstall --no-deps mujoco-core==4\.2\.0$"),
    (dict(lost=("mujoco/__init__.py", "mujoco/_structs.py")), r"\(mujoco/__init__\.py and 1 more missing"),
])
def test_a_broken_layout_is_named_with_its_repair(tmp_path, layout, expected):
    line = install_check.problem([str(_site(tmp_path, **layout))])
    assert line is not None and "\n" not in line
    assert re.search(expected, line), line


def test_no_mujoco_at_all(tmp_path):
    assert install_check.problem([str(tmp_path)]).startswith("MuJoCo is not installed here")


def test_two_records_over_one_folder(tmp_path):
    site = _site(tmp_path)
    (site / "mujoco_core-4.1.0.dist-info").mkdir()
    assert "several MuJoCo installations (mujoco-core 4.1.0, mujoco-core 4.2.0)" in install_check.problem([str(site)])


def _with_site(site: Path, args: list[str], cwd: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(site), *filter(None, [os.environ.get("PYTHONPATH")])])}
    return subprocess.run([sys.executable, *args], cwd=cwd, env=env, capture_output=True, text=True, timeout=120)


def test_a_command_on_a_broken_mujoco_says_one_line(tmp_path):
    """mujoco 3.3.7 unpacked over mujoco-core 4.2.0: import mujoco would end in an OSError about libmujoco.so.3."""
    site = _site(tmp_path, meta="3.3.7")
    work = tmp_path / "work"
    work.mkdir()
    res = _with_site(site, ["-m", "twin.run", "--profile", "regular", "--out", "r"], work)
    assert res.returncode == 1 and res.stdout == ""
    assert res.stderr.startswith("twin: error: mujoco 3.3.7 and mujoco-core 4.2.0 are unpacked into the one folder")
    assert len(res.stderr.splitlines()) == 1, res.stderr
    assert not any(work.iterdir())


def test_a_library_user_gets_an_import_error(tmp_path):
    site = _site(tmp_path, lost=("mujoco/__init__.py",))
    code = ("try:\n    import twin\nexcept ImportError as e:\n"
            "    print(type(e).__name__, isinstance(e, ImportError), str(e).split(' (')[0])\n")
    res = _with_site(site, ["-c", code], tmp_path)
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip() == "BrokenInstall True mujoco-core 4.2.0 has lost files"
