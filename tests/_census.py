"""What the tests that hold a user's files to the byte share with tools/bad_input_census.py: its snapshot and its cases."""

from __future__ import annotations

import importlib.util
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent


def _load():
    spec = importlib.util.spec_from_file_location("bad_input_census", REPO / "tools" / "bad_input_census.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


census = _load()  # the developer script, as a module
snapshot = census.snapshot


def cases(issue: int) -> list:
    """The census cases numbered `issue` (28: outputs, 29: values), as (name, setup, argv, expect[, must say])."""
    return [c for c in census.cases(REPO) if c[0].startswith(f"{issue} ")]
