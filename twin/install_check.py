"""Is the MuJoCo twin imports one that can work? Checked from the installed files alone, when twin is imported.

pip unpacks every distribution into site-packages without asking whether
another one owns the same files, and `pip check` compares only version
requirements. Two layouts then break ``import mujoco`` with messages that name
neither cause (measured with mujoco 3.3.7 / mujoco-core 4.2.0):

- another major version unpacked over mujoco-core (``mujoco`` 3.x, the
  bindings and the engine in one distribution, installed before twin): the
  two share ``mujoco/``, and importing it fails with
  ``OSError: libmujoco.so.3.x ...``;
- a half-uninstalled metapackage: ``mujoco`` 4.x is only a metapackage, but
  its RECORD lists ``mujoco/__init__.py``, so ``pip uninstall mujoco`` deletes
  mujoco-core's ``__init__.py`` (``module 'mujoco' has no attribute 'MjSpec'``).

This module reads the ``*.dist-info`` folders beside the ``mujoco/`` folder
that Python would import, and each file mujoco-core's RECORD lists: a few
milliseconds, no MuJoCo imported (importlib.metadata alone costs about 80 ms
to import, more than twin's own start). :func:`problem` returns the one line
that names the versions found and the command that repairs them.
"""

from __future__ import annotations

import os
import sys

# pyproject.toml's requirement on MuJoCo (tests/test_install_check.py keeps the two equal).
MUJOCO_REQUIREMENT = "mujoco-core>=4.0.1,<5"
MUJOCO_MAJOR = 4
REPAIR = f"pip install '{MUJOCO_REQUIREMENT}'"



def _mujoco_site(path: list[str]) -> str | None:
    """The first folder on `path` holding the mujoco package that `import mujoco` would load."""
    for entry in path:
        entry = entry or os.getcwd()
        if os.path.isfile(os.path.join(entry, "mujoco", "__init__.py")) or os.path.isdir(os.path.join(entry, "mujoco")):
            return entry
    return None


def _dists(site: str) -> dict[str, list[str]]:
    """{'mujoco': [versions], 'mujoco_core': [versions]} of the dist-info folders in `site`."""
    found: dict[str, list[str]] = {"mujoco": [], "mujoco_core": []}
    try:
        names = os.listdir(site)
    except OSError:
        return found
    for name in names:  # NAME-VERSION.dist-info (no `re`: twin's import stays light)
        stem, dot, suffix = name.rpartition(".")
        dist, dash, version = stem.partition("-")
        if suffix == "dist-info" and dash and "-" not in version and dist.lower() in found:
            found[dist.lower()].append(version)
    return found


def _missing_files(site: str, version: str) -> list[str]:
    """The files of mujoco-core's RECORD under mujoco/ that are not on disk (compiled caches aside)."""
    record = os.path.join(site, f"mujoco_core-{version}.dist-info", "RECORD")
    try:
        with open(record, encoding="utf-8") as f:
            lines = f.read().splitlines()
    except OSError:
        return []  # no record to check against: say nothing rather than guess
    missing = []
    for line in lines:
        name = line.split(",", 1)[0]
        if name.startswith("mujoco/") and "__pycache__" not in name and not os.path.exists(os.path.join(site, name)):
            missing.append(name)
    return missing


def problem(path: list[str] | None = None) -> str | None:
    """One line saying why the MuJoCo on `path` (default sys.path) cannot work with twin, or None when it can."""
    site = _mujoco_site(sys.path if path is None else path)
    if site is None:
        return f"MuJoCo is not installed here ({sys.executable}); install it with: {REPAIR}"
    dists = _dists(site)
    cores, metas = dists["mujoco_core"], dists["mujoco"]
    folder = os.path.join(site, "mujoco")
    if not cores and not metas:
        return None  # a MuJoCo built from source or put on the path by hand: nothing to check it against
    if len(cores) > 1 or len(metas) > 1:
        found = ", ".join([f"mujoco {v}" for v in sorted(metas)] + [f"mujoco-core {v}" for v in sorted(cores)])
        return (f"{site} holds the records of several MuJoCo installations ({found}) over one mujoco/ folder; repair: "
                f"pip uninstall -y mujoco mujoco-core, then {REPAIR}")
    core = cores[0] if cores else None
    meta = metas[0] if metas else None
    if core is None:
        return (f"twin needs mujoco-core {MUJOCO_MAJOR} but {folder} is mujoco {meta}'s; install twin in its own virtual "
                f"environment, or repair this one: pip uninstall -y mujoco, then {REPAIR}")
    if meta is not None and meta != core:
        # mujoco 4.x requires mujoco-core of its own version; any other pair shares mujoco/ with mismatched files.
        return (f"mujoco {meta} and mujoco-core {core} are unpacked into the one folder {folder}, which breaks both; "
                f"keep mujoco {meta} in another virtual environment, and repair this one: "
                f"pip uninstall -y mujoco mujoco-core, then {REPAIR}")
    if core.split(".")[0] != str(MUJOCO_MAJOR):
        return f"twin needs mujoco-core {MUJOCO_MAJOR}, found mujoco-core {core}; repair: {REPAIR}"
    missing = _missing_files(site, core)
    if missing:
        more = f" and {len(missing) - 1} more" if len(missing) > 1 else ""
        return (f"mujoco-core {core} has lost files ({missing[0]}{more} missing from {folder}), as `pip uninstall mujoco` "
                f"leaves it: the metapackage lists mujoco-core's __init__.py as its own; repair: "
                f"pip install --force-reinstall --no-deps mujoco-core=={core}")
    return None
