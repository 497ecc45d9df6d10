"""The virtual device's injected faults (dropped, corrupted and delayed frames, an unplugged port) and its own record of every frame it produced (--record): the truth a capture is checked against."""

from __future__ import annotations

import csv
import dataclasses
import os
from pathlib import Path
from twin.hardware import protocol as P
from twin.errors import InputError


RECORD_COLUMNS = ("index", "seq", "msg_id", "tick", "cycle", "step_index", "encoder_count", "command",
                  "gyro_x_count", "gyro_y_count", "gyro_z_count", "accel_x_count", "accel_y_count",
                  "accel_z_count", "status", "fault", "due_s")


@dataclasses.dataclass
class FaultPlan:
    """Faults to inject: periodic or random per frame, and timed events in a run.

    Parameters
    ----------
    corrupt_every, drop_every : int
        Corrupt / drop every N-th frame sent (0: never). Frame indices count
        from power-on, all frame types.
    corrupt_prob, drop_prob : float
        Or at random, with this probability per frame.
    lose_commands_every : int
        Ignore every N-th command frame received, as if lost on the way in.
    disconnect_after_s : float or None
        Device seconds after START at which the port goes away.
    unplug_after_s : float or None
        Device seconds after START at which the USB link drops (the pty closed, the link removed) ...
    unplug_for_s : float
        ... for this many device seconds (its frames lost), before a new pty comes up behind the link.
    clock_drift_ppm : float
        The device clock's rate error against the host's (positive: fast).
    time_offset_s : float
        Jump of the tick counter, applied once, time_offset_at_s device seconds after START.
    seed : int
        Seed of the random choices (which frames, which byte, which value).
    """

    corrupt_every: int = 0
    drop_every: int = 0
    corrupt_prob: float = 0.0
    drop_prob: float = 0.0
    lose_commands_every: int = 0
    disconnect_after_s: float | None = None
    clock_drift_ppm: float = 0.0
    time_offset_s: float = 0.0
    time_offset_at_s: float = 1.0
    seed: int = 0
    unplug_after_s: float | None = None
    unplug_for_s: float = 2.0


class Record:
    """The device's own account of every frame it produced (CSV, flushed every loop round)."""

    def __init__(self, path: str | Path | None):
        self.path = Path(path) if path else None
        self._f = self._w = None
        if self.path is not None:
            # A new file only: never truncate one (a user's data, an earlier record) nor write through a symlink.
            flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_NOFOLLOW", 0)
            try:
                fd = os.open(self.path, flags, 0o666)
            except FileExistsError:
                raise InputError(f"--record {self.path} exists: a record is a log, give a new file name") from None
            except OSError as e:
                raise InputError(f"--record {self.path}: cannot create it ({e.strerror})") from None
            self._f = os.fdopen(fd, "w", newline="")  # noqa: SIM115 - closed in close()
            self._w = csv.writer(self._f)
        if self._w:
            self._w.writerow(RECORD_COLUMNS)

    def add(self, index: int, seq: int, msg: tuple, fault: str, cycle: int | None = None, due_s: float | None = None) -> None:
        """One frame; due_s: the time.monotonic() at which the device's clock released it (telemetry)."""
        if self._w is None:
            return
        msg_id = P.MESSAGE_IDS[type(msg)]
        if msg_id == P.TELEMETRY:
            self._w.writerow((index, seq, msg_id, msg.tick, cycle, msg.step_index, msg.encoder_count,
                              repr(msg.command), *msg[4:10], msg.status, fault, "" if due_s is None else repr(due_s)))
        else:
            self._w.writerow((index, seq, msg_id) + ("",) * (len(RECORD_COLUMNS) - 5) + (fault, ""))

    def flush(self) -> None:
        if self._f:
            self._f.flush()

    def close(self) -> None:
        if self._f:
            self._f.close()
            self._f = None
            self._w = None
