"""capture --reconnect: wait for the same port path to come back, check that the device carried on, and account for the gap."""

from __future__ import annotations

import datetime
import json
import time
from twin.hardware import protocol as P
from twin.errors import InputError
from twin.hardware.link import open_port
from twin.hardware.capfile import DIR_NOTE, DIR_RX
from twin.hardware.linkstats import LinkStats


# ---- reconnecting (capture --reconnect) ---------------------------------------------------------

# A board reset re-enumerates in 1-3 s (USB reset, CDC descriptors, udev's rule); a cable pulled and pushed back
# in by hand takes a few seconds more. 30 s covers both with room, and is short enough that a rig really gone
# ends the capture while someone is still watching it.
RECONNECT_DEFAULT_S = 30.0
RECONNECT_POLL_S = 0.05  # between tries to reopen the port: a re-enumerated port is back ~50 ms sooner, for no load


def _utc(host_ns: int) -> str:
    return datetime.datetime.fromtimestamp(host_ns / 1e9, datetime.UTC).isoformat(timespec="milliseconds")


def wait_for_port(url: str, wait_s: float):
    """Reopen the port as soon as its path is back (a re-enumerated USB port, a re-pointed link); None after wait_s.

    The port's input buffer is kept: what waits in it was sent after the
    reconnection, and belongs to the run.
    """
    deadline = time.monotonic() + wait_s
    while True:
        try:
            return open_port(url)
        except InputError:  # not there yet (no such file), or udev not done with it (permission, busy)
            pass
        if time.monotonic() >= deadline:
            return None
        time.sleep(RECONNECT_POLL_S)


class Resync:
    """Checks that the telemetry after a reconnection continues the run the device was streaming before it.

    It stands between the link and LinkStats (the client's on_frame). After
    expect(), the first telemetry frame must carry the same seq numbering and
    tick counter (LinkStats finds no seq restart, duplicate or time jump at
    it: the frames of the gap are counted lost, and the device's clock ran on
    through it); a device that reset while away (a new seq, its tick from 0)
    breaks the run, and the capture ends there.
    """

    def __init__(self, stats: LinkStats):
        self.stats = stats
        self.waiting = False
        self.broken: str | None = None
        self._marks = (0, 0, 0)

    def expect(self) -> None:
        s = self.stats
        self.waiting = True
        self._marks = (s.seq_restarts, s.duplicates, s.time_jumps)

    def frame(self, frame: P.Frame, host_ns: int) -> None:
        s = self.stats
        s.add_frame(frame, host_ns)
        if not self.waiting or type(frame.message) is not P.Telemetry:
            return
        self.waiting = False
        restarts, duplicates, jumps = (n - m for n, m in zip((s.seq_restarts, s.duplicates, s.time_jumps), self._marks))
        if restarts or duplicates or jumps:
            self.broken = (f"the device's seq or tick did not continue across the gap (seq restarts {restarts}, "
                           f"duplicates {duplicates}, time jumps {jumps}): it restarted, this is not the same run")


def reconnect_gaps(stats: LinkStats, records: list) -> list[dict]:
    """meta.json's capture.reconnects: each gap capture --reconnect bridged, from the file's notes and frames.

    A gap runs from the "lost" note (the host saw the port go) to the
    "reopened" note (it opened it again). Around it: the last telemetry
    frame received before and the first after. frames_lost counts the seq
    numbers between them (every device frame takes one, so the frames the
    device produced while the link was down); device_gap_s is their time
    apart on the device's clock. Each gap is also a "reconnect" fault.
    """
    gaps: list[dict] = []
    conn_of: dict[int, int] = {}  # an RX record's host time -> the connection it came on (0: before any reconnection)
    conn = 0
    for direction, t_ns, data in records:
        if direction == DIR_RX:
            conn_of.setdefault(t_ns, conn)
            continue
        if direction != DIR_NOTE:
            continue
        try:
            note = json.loads(data)
        except (ValueError, UnicodeDecodeError, RecursionError):
            continue
        event = note.get("reconnect") if isinstance(note, dict) else None
        if not isinstance(event, dict):
            continue
        if event.get("event") == "lost":
            gaps.append({"lost_ns": t_ns, "detail": event.get("detail"), "reopened_ns": None})
        elif event.get("event") == "reopened" and gaps and gaps[-1]["reopened_ns"] is None:
            gaps[-1]["reopened_ns"] = t_ns
            conn += 1
    if not gaps:
        return []
    first: dict[int, int] = {}
    last: dict[int, int] = {}
    for i, row in enumerate(stats.rows):
        c = conn_of.get(row[-1])  # a row's last field: the host time of the bytes that completed it
        if c is not None:
            first.setdefault(c, i)
            last[c] = i
    rate = stats.control_rate_hz
    out = []
    for k, g in enumerate(gaps):
        back = g["reopened_ns"]
        entry = {"port_lost_utc": _utc(g["lost_ns"]), "port_back_utc": _utc(back) if back is not None else None,
                 "port_down_s": round((back - g["lost_ns"]) / 1e9, 6) if back is not None else None,
                 "detail": g["detail"]}
        before = max((i for c, i in last.items() if c <= k), default=None)
        after = first.get(k + 1) if back is not None else None
        rb = stats.rows[before] if before is not None else None
        ra = stats.rows[after] if after is not None else None
        entry.update({
            "last_seq_before": rb[0] if rb else None, "first_seq_after": ra[0] if ra else None,
            # the trace's time base (corrected ticks / rate)
            "device_time_before_s": rb[2] / rate if rb else None, "device_time_after_s": ra[2] / rate if ra else None,
            "device_gap_s": round((ra[2] - rb[2]) / rate, 6) if rb and ra else None,
            "host_gap_s": round((ra[-1] - rb[-1]) / 1e9, 6) if rb and ra else None,  # last bytes before to first after
            # None: no telemetry on one side (the port dropped again before any came, or the capture ended)
            "frames_lost": P.seq_diff(ra[0], rb[0]) - 1 if rb and ra else None,
        })
        out.append(entry)
        stats._fault("reconnect", g["lost_ns"], port_down_s=entry["port_down_s"], frames_lost=entry["frames_lost"])
    return out
