"""A missing optional extra is one line naming the extra (twin/extras.py), not a ModuleNotFoundError traceback."""

import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from twin import extras
from twin.errors import InputError

REPO = Path(__file__).resolve().parent.parent


def test_each_extra_installs_its_module():
    optional = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["optional-dependencies"]
    for module, extra in extras.EXTRA_OF.items():
        assert any(req.startswith(f"{module}>=") for req in optional[extra]), (module, extra)


def test_a_missing_extra_names_it(monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray now fails as it does without the extra
    with pytest.raises(InputError, match=r"^--executor ray needs ray, twin's \[ray\] extra: pip install -e '\.\[ray\]'$"):
        extras.require("ray", "--executor ray")


def test_another_missing_module_is_not_blamed_on_an_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)
    with pytest.raises(ModuleNotFoundError):
        extras.require("ray_but_not_ray", "nothing")


@pytest.mark.parametrize("argv0", ["twin-profile", "-m"])
def test_a_command_that_draws_without_matplotlib(tmp_path, argv0):
    """twin-profile --plot with matplotlib absent: one line, exit 2, nothing written, named as it was typed."""
    code = ("import sys, runpy\n"
            "sys.modules['matplotlib'] = None\n"  # as if the [plot] extra were not installed
            f"sys.argv = [{argv0!r}, '--wave', 'regular', '--out', 'p.csv', '--plot', 'p.png']\n"
            "from twin.cli import run_main\n"
            "if sys.argv[0] == '-m':\n"
            "    runpy.run_module('twin.profile', run_name='__main__', alter_sys=True)\n"
            "else:\n"
            "    import twin.profile\n"
            "    sys.exit(run_main(twin.profile.main))\n")
    res = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, timeout=120)
    prog = "twin-profile" if argv0 == "twin-profile" else "twin.profile"
    assert res.returncode == 2, res.stderr
    assert res.stderr == f"{prog}: error: drawing a figure needs matplotlib, twin's [plot] extra: pip install -e '.[plot]'\n"
    assert not any(tmp_path.iterdir())
