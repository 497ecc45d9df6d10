"""The recording's names, shared by every module that logs to it: the timeline, the difference subtree, the axes."""

from __future__ import annotations

import numpy as np
import rerun as rr

TIMELINE = "profile_time"
DIFFERENCE = "difference"
AXIS_NAMES = ("x", "y", "z")


def time_column(time_s: np.ndarray) -> rr.TimeColumn:
    """The profile_time index in whole nanoseconds, rounded: rerun's own float conversion truncates
    (4.103 s would become 4102999999 ns, off the run folder's 1 ms grid)."""
    return rr.TimeColumn(TIMELINE, duration=np.rint(np.asarray(time_s) * 1e9).astype("timedelta64[ns]"))
