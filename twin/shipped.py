"""Where the files twin ships are: the parameter TOMLs, the MJCF, the profiles and the controller's C sources.

The one place that knows both layouts:

- installed (a wheel, ``pip install twin-*.whl`` or ``pip install .``): the
  wheel carries them inside the package, as ``twin/_shipped/assets`` and
  ``twin/_shipped/firmware/core`` (pyproject.toml's wheel ``sources`` mapping), found
  through ``importlib.resources``;
- a clone (``pip install -e .``): the repository's own ``assets/`` and
  ``firmware/core``, beside the ``twin/`` package.

A user's own rig: ``TWIN_RIG_DIR`` names a folder laid out as ``assets/``
(``params/NAME.toml``, ``simulator/simulator_AXIS.xml``, ``profiles/...``).
Each file it holds replaces the shipped file of the same name, the others come
from the shipped set, and every run's meta.json records the folder and the
files taken from it (:func:`rig_dir_record`). A file there that replaces no
shipped file (a misspelt name) is refused, not silently ignored.
"""

from __future__ import annotations

import functools
import importlib.resources
import os
from pathlib import Path

from twin.errors import InputError

RIG_DIR_ENV = "TWIN_RIG_DIR"
# The kinds of file a rig folder may replace, by subfolder (the others, a README or notes, are the user's own).
_REPLACEABLE = {"params": ".toml", "simulator": ".xml", "profiles": ".csv"}


@functools.lru_cache(maxsize=1)
def _layout() -> tuple[str, Path]:
    """('installed' | 'clone', the folder holding assets/ and firmware/)."""
    package = importlib.resources.files("twin")
    if not isinstance(package, Path):
        raise InputError(f"twin is installed inside an archive ({package}); install it unpacked (pip install twin)")
    installed = package / "_shipped"
    if installed.is_dir():
        return "installed", installed
    # The clone: the repository that holds this package (its pyproject.toml names the project).
    root = package.parent
    pyproject = root / "pyproject.toml"
    if (root / "assets").is_dir() and pyproject.is_file() and 'name = "twin"' in pyproject.read_text(errors="replace"):
        return "clone", root
    raise InputError(f"twin's shipped files (assets/, firmware/core) are missing: neither {installed} nor a clone's "
                     f"{root / 'assets'} exists; reinstall twin (pip install --force-reinstall twin-*.whl, or "
                     "pip install -e . in a clone)")


def layout() -> str:
    """'installed' or 'clone' (docs/install.md)."""
    return _layout()[0]


def shipped_assets_dir() -> Path:
    """The shipped assets folder (params/, simulator/, profiles/), whatever TWIN_RIG_DIR says."""
    return _layout()[1] / "assets"


def firmware_core_dir() -> Path:
    """The firmware's portable core (the sequence controller's C source the compiled loop includes)."""
    return _layout()[1] / "firmware" / "core"


def rig_dir() -> Path | None:
    """The user's rig folder (TWIN_RIG_DIR), checked; None when it is not set."""
    text = os.environ.get(RIG_DIR_ENV, "")
    if not text:
        return None
    return _checked_rig_dir(text)


@functools.lru_cache(maxsize=4)
def _checked_rig_dir(text: str) -> Path:
    path = Path(text).expanduser().absolute()
    where = f"{RIG_DIR_ENV}={text}"
    if not path.is_dir():
        raise InputError(f"{where}: no such folder")
    subfolders = [s for s in _REPLACEABLE if (path / s).is_dir()]
    if not subfolders:
        raise InputError(f"{where}: holds none of {', '.join(f'{s}/' for s in _REPLACEABLE)}: it is laid out as "
                         f"twin's assets folder ({shipped_assets_dir()}), e.g. params/motor.toml")
    shipped = shipped_assets_dir()
    for sub in subfolders:
        for f in sorted((path / sub).iterdir()):
            if f.suffix == _REPLACEABLE[sub] and not (shipped / sub / f.name).is_file():
                names = ", ".join(sorted(p.name for p in (shipped / sub).glob(f"*{_REPLACEABLE[sub]}")))
                raise InputError(f"{where}: {sub}/{f.name} replaces no shipped file (the shipped {sub}/ holds {names})")
    return path


def asset(relative: str) -> Path:
    """The file at `relative` under the assets folder (e.g. 'params/motor.toml'): the rig folder's, else the shipped one."""
    rig = rig_dir()
    if rig is not None and (rig / relative).is_file():
        return rig / relative
    return shipped_assets_dir() / relative


def rig_dir_record() -> dict | None:
    """meta.json's "rig_dir": the folder TWIN_RIG_DIR named and the files taken from it, or None (the shipped set)."""
    rig = rig_dir()
    if rig is None:
        return None
    files = sorted(f"{sub}/{f.name}" for sub, suffix in _REPLACEABLE.items() if (rig / sub).is_dir()
                   for f in (rig / sub).iterdir() if f.suffix == suffix and f.is_file())
    return {"path": str(rig), "files": files}
