"""Console scripts: every command of twin/ is also `twin-<command>`, and behaves as `python -m twin.<command>`."""

import importlib.metadata
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from twin import console

REPO = Path(__file__).resolve().parent.parent
# The command modules: twin/*.py with a main, the foundation (errors, params, cli, output, csvread, shipped, install_check,
# extras) and this module aside.
COMMANDS = sorted(p.stem for p in (REPO / "twin").glob("*.py")
                  if p.stem not in ("__init__", "errors", "params", "cli", "output", "csvread", "console", "shipped",
                                    "install_check", "extras"))


def test_every_command_has_a_console_script():
    scripts = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["scripts"]
    assert sorted(scripts) == sorted(f"twin-{c.replace('_', '-')}" for c in COMMANDS)
    for c in COMMANDS:
        assert scripts[f"twin-{c.replace('_', '-')}"] == f"twin.console:{c}" and callable(getattr(console, c))
        assert callable(importlib.import_module(f"twin.{c}").main)


def _script(name: str) -> str:
    """The installed script (the README's install puts them beside this Python); a stale install is said so."""
    found = shutil.which(name, path=str(Path(sys.executable).parent)) or shutil.which(name)
    installed = {e.name for e in importlib.metadata.entry_points(group="console_scripts")}
    if found is None or name not in installed:
        pytest.fail(f"{name} is not installed: run the README's install command again (pip install -e '.[test]')")
    return found


@pytest.mark.parametrize("name", ["twin-run", "twin-capture", "twin-import-log"])
def test_script_is_the_module(name, tmp_path):
    module = "twin." + name.removeprefix("twin-").replace("-", "_")
    script = subprocess.run([_script(name), "--help"], capture_output=True, text=True, timeout=120, cwd=tmp_path)
    as_module = subprocess.run([sys.executable, "-m", module, "--help"], capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert script.returncode == as_module.returncode == 0
    # The same help, each naming the command as it was typed.
    assert script.stdout.startswith(f"usage: {name} ") and as_module.stdout.startswith(f"usage: {module} ")
    assert script.stdout.replace(name, module) == as_module.stdout


def test_python_m_errors_name_the_module(tmp_path):
    res = subprocess.run([sys.executable, "-m", "twin.run", "--seed", "-1"], capture_output=True, text=True,
                         timeout=120, cwd=tmp_path)
    assert res.returncode == 2 and res.stderr.startswith("twin.run: error:") and len(res.stderr.splitlines()) == 1


def test_bad_input_is_one_line_and_exit_2(tmp_path):
    res = subprocess.run([_script("twin-run"), "--seed", "-1"], capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert res.returncode == 2 and res.stdout == ""
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("twin-run: error:") and "seed" in lines[0]
    assert not any(tmp_path.iterdir())  # nothing written
