"""What the tests that hold a user's files to the byte share with tools/bad_input_census.py: its snapshot and its cases."""

from __future__ import annotations

from _tools import REPO, load_tool

census = load_tool("bad_input_census")  # the developer script, as a module
snapshot = census.snapshot


def cases(issue: int) -> list:
    """The census cases numbered `issue` (28: outputs, 29: values), as (name, setup, argv, expect[, must say])."""
    return [c for c in census.cases(REPO) if c[0].startswith(f"{issue} ")]
