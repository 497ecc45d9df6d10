"""Capture the device's telemetry into a hardware run folder, keeping every byte received.

    python -m twin.capture --port /dev/ttyACM0 --out runs/hw1 --duration 20 --start --profile regular
    python -m twin.capture --port /dev/pts/3 --out runs/hw2              # listen until the run ends
    python -m twin.capture --from-raw runs/hw2.cap --out runs/hw2        # convert a capture again

While capturing, every chunk of bytes the port gives is appended to the raw
capture file (``OUT.cap`` by default) the moment it arrives, one write per
chunk, so a killed process or a pulled cable loses nothing that was received;
the file is fsync'ed every second. A progress line shows the frames, their
rate, bad frames (CRC or framing), frames lost (gaps in the seq numbers) and
time jumps. At the end the raw file is decoded again, from disk, into the run
folder (twin.runfolder.hwrun), and moved into it as raw.cap; meta.json lists every
fault seen.

--duration counts device seconds (the tick counter), which on the rig are
wall seconds; with the virtual device's --speed they pass faster. Without it,
the capture ends when the profile ends (ST_DONE), on Ctrl-C, when the device
goes silent, or when the port disconnects.

--reconnect [SECONDS] (default 30): on a disconnect, wait for the same port
path to come back (a loose cable, a board re-enumerating under its udev
name), check that the device's seq and tick carry on, and go on writing the
same raw file and run folder; meta.json's capture.reconnects lists each gap
(port down, device time lost, frames lost). If the port does not come back
within the wait, or the device restarted meanwhile, the capture ends as a
cut-short one.

Exit status: 0 done, 1 the device refused or did not answer, 2 bad input,
3 cut short (disconnect, silence, or a device restarted during a reconnect):
the run folder then holds every frame received up to the last good one.

The raw capture file (TWINCAP2; all integers little-endian)::

    magic        9 bytes   b"TWINCAP2\n"
    header       one line  a JSON object (port, duration_s, profile, axis, seed, started_utc,
                           host, protocol_version, label_synthetic), then b"\n"
    records, each:
      sync         4 bytes   9E 54 57 D3 (RECORD_SYNC)
      direction    u8        0 DIR_RX bytes received, 1 DIR_TX frame sent, 2 DIR_NOTE a JSON note
      length       u32       bytes of data
      host_time_ns i64       host clock when the bytes arrived or left [ns since the epoch]
      fields_crc   u32       CRC-32 (zlib.crc32) of direction, length and host_time_ns (13 bytes)
      data         length bytes
      record_crc   u32       CRC-32 of direction, length, host_time_ns and data

The reader takes a record where the sync marker is and both CRCs check. A
record whose fields_crc checks but whose data or record_crc run past the
file's end was cut short (a killed process): it keeps the bytes it has (not
checked: their CRC was never written), and the bytes missing are reported
as a truncated frame. Anywhere else the bytes are damaged: the reader
searches forward for the next sync marker whose record checks, and skips
the bytes between as one damaged span (byte offsets, the records that began
in it); meta.json lists each span ("damaged_span" faults), --from-raw still
converts what was read, exit 0, with one warning line on stderr. The length
is only trusted once fields_crc checks, so a damaged length cannot pass for
a cut (which would lose the rest of the file). A damaged header line is bad
input (exit 2). TWINCAP1 files (records ``direction u8 | length u32 |
host_time_ns i64 | data``, no sync marker, no CRC) are still read, without
any resynchronisation.
"""

from __future__ import annotations

import collections
import dataclasses
import datetime
import json
import math
import os
import struct
import sys
import threading
import time
import zlib
from pathlib import Path

import numpy as np

from twin.sensor import imu
from twin.runfolder import hwrun, runs
from twin.hardware import protocol as P
from twin.rig.controller import CONTROL_RATE_HZ
from twin.cli import Parser, check_out, seed as seed_arg
from twin.errors import InputError
from twin.hardware.link import DEFAULT_RETRIES, DEFAULT_TIMEOUT_S, DeviceClient, DeviceRefused, LinkError, open_port

RAW_MAGIC = b"TWINCAP2\n"  # the format written: records with a sync marker and CRC-32s (the module docstring)
RAW_MAGIC_V1 = b"TWINCAP1\n"  # the first format (no sync marker, no CRC), still read
# Starts every TWINCAP2 record. Both end bytes are >= 0x80, which json.dumps (ASCII only) never
# writes into a note; in random bytes it turns up once in 2**32 positions, and such a chance
# hit is rejected by the record's CRCs.
RECORD_SYNC = b"\x9eTW\xd3"
_FIELDS = struct.Struct("<BIq")  # direction, byte count, host time [ns since the epoch]: a TWINCAP1 record's header
_RECORD = struct.Struct("<4sBIqI")  # sync, the three fields, CRC-32 of the three fields' 13 bytes
_RECORD_CRC = struct.Struct("<I")  # after the bytes: CRC-32 of the three fields' 13 bytes and the bytes
HEADER_FIELD_TYPES = {  # what convert reads from a capture's header line; other fields are kept as they are
    "port": (str,), "duration_s": (int, float), "profile": (str,), "axis": (str,), "seed": (int,),
    "started_utc": (str,), "host": (str,), "protocol_version": (int,), "label_synthetic": (str,),
}
DIR_RX, DIR_TX, DIR_NOTE = 0, 1, 2
FSYNC_EVERY_S = 1.0
MAX_FAULT_EVENTS = 1000  # per capture, in meta.json; the counts are always complete
DRIFT_MIN_SPAN_S = 1.0  # shorter captures give no drift estimate
DRIFT_WINDOWS = 20
EXIT_DEVICE = 1
EXIT_CUT_SHORT = 3


# ---- the raw capture file ------------------------------------------------------------------

class RawWriter:
    """Append-only capture file: magic line, JSON header line, then records (TWINCAP2, the module docstring).

    Each record is ``sync | direction u8 | length u32 | host_time_ns i64 |
    header CRC-32 | bytes | record CRC-32`` (little-endian): DIR_RX bytes
    received, DIR_TX frames sent, DIR_NOTE a JSON note (the START seq, the
    reason the capture ended). Written with one os.write per record (no
    user-space buffer to lose) from the reader thread and the main thread.
    """

    def __init__(self, path: str | Path, header: dict):
        self.path = Path(path)
        try:
            self._fd = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
        except FileExistsError:
            raise InputError(f"{self.path} exists: convert it with --from-raw, or remove it") from None
        except OSError as e:
            raise InputError(f"cannot create {self.path}: {e.strerror}") from None
        self._lock = threading.Lock()
        self._last_sync = time.monotonic()
        self.bytes_written = 0
        self._write_all(RAW_MAGIC + json.dumps(header).encode() + b"\n")

    def _write_all(self, data: bytes) -> None:
        view = memoryview(data)
        while view:
            n = os.write(self._fd, view)
            view = view[n:]
        self.bytes_written += len(data)

    def write(self, direction: int, data: bytes, host_time_ns: int) -> None:
        with self._lock:
            if self._fd < 0:
                return
            self._write_all(pack_record(direction, data, host_time_ns))
            now = time.monotonic()
            if now - self._last_sync >= FSYNC_EVERY_S:
                os.fsync(self._fd)
                self._last_sync = now

    def note(self, **fields) -> None:
        self.write(DIR_NOTE, json.dumps(fields).encode(), time.time_ns())

    def close(self) -> None:
        with self._lock:
            if self._fd >= 0:
                os.fsync(self._fd)
                os.close(self._fd)
                self._fd = -1


def pack_record(direction: int, data: bytes, host_time_ns: int) -> bytes:
    """One TWINCAP2 record: sync, fields, the fields' CRC-32, the bytes, the CRC-32 of fields and bytes."""
    fields = _FIELDS.pack(direction, len(data), host_time_ns)
    fields_crc = zlib.crc32(fields)
    return (RECORD_SYNC + fields + _RECORD_CRC.pack(fields_crc) + data
            + _RECORD_CRC.pack(zlib.crc32(data, fields_crc)))  # crc32(data, crc32(fields)) = crc32(fields + data)


@dataclasses.dataclass(frozen=True)
class DamagedSpan:
    """Bytes of a capture file that hold no record that checks, skipped by the reader.

    records_lost: the sync markers in the span, i.e. the records that began
    there (a record whose own marker was damaged too is not counted).
    after_host_time_ns: the host time of the last good record before the span
    (None: the span starts at the first record).
    next_record: the index, in the records read, of the first one after the span.
    """

    start_byte: int  # file offset of the first byte skipped
    end_byte: int  # file offset of the first byte after the span: the next good record, or the file's end
    records_lost: int
    after_host_time_ns: int | None
    next_record: int

    @property
    def bytes(self) -> int:
        return self.end_byte - self.start_byte


@dataclasses.dataclass(frozen=True)
class RawCapture:
    """A capture file as read: its header, the records that check, and what could not be read."""

    header: dict
    records: list[tuple[int, int, bytes]]  # (direction, host_time_ns, data)
    cut_bytes: int  # bytes missing from a last record cut short at the file's end (a killed process)
    damaged: list[DamagedSpan]  # always empty for TWINCAP1, which has nothing to check a record with
    format: str  # "TWINCAP2" or "TWINCAP1"


def read_raw(path: str | Path) -> tuple[dict, list[tuple[int, int, bytes]], int]:
    """A capture file: (header, records as (direction, host_time_ns, data), bytes of a cut-off last record).

    The damaged spans skipped are in read_capture's answer only: convert uses that.
    """
    c = read_capture(path)
    return c.header, c.records, c.cut_bytes


def read_capture(path: str | Path) -> RawCapture:
    """Read a capture file (TWINCAP2, or the older TWINCAP1), skipping and listing damaged spans.

    A last record cut short (the process was killed mid-write) keeps the bytes
    it has. A header line that is not a JSON object of the expected field
    types is InputError: nothing in the file can be trusted to say what it is.
    """
    path = Path(path)
    try:
        blob = path.read_bytes()
    except FileNotFoundError:
        raise InputError(f"{path}: no such capture file") from None
    except OSError as e:
        raise InputError(f"{path}: cannot read ({e.strerror})") from None
    magic = blob[: len(RAW_MAGIC)]
    if magic not in (RAW_MAGIC, RAW_MAGIC_V1):
        raise InputError(f"{path}: not a capture file (it does not start with {RAW_MAGIC!r} or {RAW_MAGIC_V1!r})")
    end = blob.find(b"\n", len(magic))
    if end < 0:
        raise InputError(f"{path}: damaged capture header (no end of line after the JSON header)")
    header = _parse_header(path, blob[len(magic) : end])
    if magic == RAW_MAGIC_V1:
        records, cut = _records_v1(blob, end + 1)
        return RawCapture(header, records, cut, [], "TWINCAP1")
    records, cut, damaged = _records_v2(blob, end + 1)
    return RawCapture(header, records, cut, damaged, "TWINCAP2")


def _parse_header(path: Path, line: bytes) -> dict:
    try:
        header = json.loads(line)
    except (ValueError, RecursionError):  # UnicodeDecodeError is a ValueError; RecursionError: [[[[... nested too deep
        raise InputError(f"{path}: damaged capture header (not JSON)") from None
    if not isinstance(header, dict):
        raise InputError(f"{path}: damaged capture header (a JSON {type(header).__name__}, not an object)")
    for name, types in HEADER_FIELD_TYPES.items():
        value = header.get(name)
        if value is not None and (isinstance(value, bool) or not isinstance(value, types)):
            raise InputError(f"{path}: damaged capture header (field {name!r} is {value!r}, "
                             f"not {' or '.join(t.__name__ for t in types)})")
    duration_s = header.get("duration_s")
    if duration_s is not None and not (math.isfinite(duration_s) and duration_s > 0):
        raise InputError(f"{path}: damaged capture header (duration_s {duration_s!r} is not a positive number of seconds)")
    return header


def _records_v1(blob: bytes, pos: int) -> tuple[list, int]:
    """TWINCAP1: ``direction u8 | length u32 | host_time_ns i64 | bytes``, nothing to check them with."""
    records, n, cut = [], len(blob), 0
    while pos + _FIELDS.size <= n:
        direction, length, t_ns = _FIELDS.unpack_from(blob, pos)
        data = blob[pos + _FIELDS.size : pos + _FIELDS.size + length]
        if len(data) < length:
            cut = length - len(data)
        records.append((direction, t_ns, data))
        pos += _FIELDS.size + length
    return records, cut


def _records_v2(blob: bytes, pos: int) -> tuple[list, int, list[DamagedSpan]]:
    """TWINCAP2's records from `pos`: (records, cut bytes, damaged spans).

    At a record's start, take it if its sync marker and both CRC-32s check.
    A record whose header checks but whose bytes run past the file's end was
    cut short (a killed process): keep the bytes it has and stop. A header
    that checks is needed for that, so a damaged length is never taken for a
    cut (it would swallow the rest of the file). Otherwise the bytes are
    damaged: search forward for the next sync marker whose record checks,
    and list the bytes skipped as one span. Fewer bytes than a record header
    at the end, starting as a marker does, are a header cut short: dropped,
    as they hold no data.
    """
    records: list = []
    damaged: list[DamagedSpan] = []
    n, cut = len(blob), 0
    span_start: int | None = None
    last_t_ns: int | None = None
    while pos < n:
        got = _record_at(blob, pos)
        if got is None:  # not a record that checks: damaged from here to the next one that does
            if span_start is None:
                span_start = pos
            nxt = blob.find(RECORD_SYNC, pos + 1)
            pos = n if nxt < 0 else nxt
            continue
        if span_start is not None:
            damaged.append(DamagedSpan(span_start, pos, blob.count(RECORD_SYNC, span_start, pos), last_t_ns,
                                       len(records)))
            span_start = None
        direction, t_ns, data, next_pos, missing = got
        if direction is not None:
            records.append((direction, t_ns, data))
            last_t_ns = t_ns
        cut = missing
        pos = next_pos
    if span_start is not None:
        damaged.append(DamagedSpan(span_start, n, blob.count(RECORD_SYNC, span_start, n), last_t_ns, len(records)))
    return records, cut, damaged


def _record_at(blob: bytes, pos: int):
    """The record at `pos` if it checks: (direction, host_time_ns, data, next position, bytes cut), else None.

    direction is None for a record header cut short at the file's end.
    """
    n = len(blob)
    if n - pos < _RECORD.size:
        tail = blob[pos:]
        if RECORD_SYNC.startswith(tail[: len(RECORD_SYNC)]):  # the start of a header the process was killed writing
            return None, 0, b"", n, 0
        return None
    sync, direction, length, t_ns, fields_crc = _RECORD.unpack_from(blob, pos)
    if sync != RECORD_SYNC:
        return None
    data_at = pos + _RECORD.size
    if zlib.crc32(blob[pos + len(RECORD_SYNC) : data_at - _RECORD_CRC.size]) != fields_crc:
        return None
    data_end = data_at + length
    if data_end + _RECORD_CRC.size > n:  # cut short: the header checks, the bytes run past the file's end
        data = blob[data_at:data_end]
        return direction, t_ns, data, n, length - len(data)
    data = blob[data_at:data_end]
    if _RECORD_CRC.unpack_from(blob, data_end)[0] != zlib.crc32(data, fields_crc):
        return None
    return direction, t_ns, data, data_end + _RECORD_CRC.size, 0


# ---- what the stream says ------------------------------------------------------------------------

class LinkStats:
    """Frames checked one by one: seq gaps, bad frames, time jumps; telemetry rows kept.

    Used live (fed from the reader thread, for the progress line and the end
    conditions) and again offline on the raw file, so what meta.json says is
    what the file holds.

    Parameters
    ----------
    duration_s : float, optional
        Keep telemetry for this many device seconds from the first kept frame.
    control_rate_hz : int
        Tick rate (10 kHz).

    Notes
    -----
    Lost frames are gaps in the seq numbers (every device frame has one).
    A time jump is a tick step that the frames between cannot explain: with
    no frame lost, the step must be one telemetry period; with k lost, a
    multiple of it up to k + 1 periods. The jump is taken out of the time base
    (the frames are consecutive, so the clock jumped, not the data) and
    reported. Errors before the first good frame are the tail of a frame that
    was cut when the port was opened, counted apart as sync errors. Once the
    duration is complete, the frames still arriving (before STOP's ACK) are
    checked for continuity but not counted: the faults describe the span kept.
    """

    def __init__(self, duration_s: float | None = None, control_rate_hz: int = CONTROL_RATE_HZ):
        self.control_rate_hz = control_rate_hz
        self.duration_ticks = round(duration_s * control_rate_hz) if duration_s else None
        self.armed = True
        self.start_seq: int | None = None
        self.info: P.Info | None = None
        self.decimation: int | None = None
        self.frames = 0
        self.other_frames = 0
        self.bad_frames: collections.Counter = collections.Counter()
        self.sync_errors = 0
        self.lost_frames = 0
        self.duplicates = 0
        self.seq_restarts = 0
        self.time_jumps = 0
        self.device_overflows = 0
        self.trimmed = 0
        self.faults: list[dict] = []
        self.fault_counts: collections.Counter = collections.Counter()
        self.rows: list[tuple] = []
        self.first_tick: int | None = None
        self.last_tick: int | None = None
        self.complete = False
        self.finished = False
        self.first_host_ns: int | None = None
        self.last_host_ns: int | None = None
        self._good_seen = False
        self._prev_seq: int | None = None
        self._prev_raw_tick: int | None = None
        self._missing = 0  # frames lost since the previous telemetry frame

    @property
    def bad_total(self) -> int:
        return sum(self.bad_frames.values())

    @property
    def telemetry_frames(self) -> int:
        return len(self.rows)

    @property
    def device_span_s(self) -> float:
        if self.first_tick is None:
            return 0.0
        return (self.last_tick - self.first_tick) / self.control_rate_hz

    def arm_on(self, start_seq: int) -> None:
        """Keep telemetry only after the ACK of the START with this seq."""
        self.start_seq = start_seq
        self.armed = False

    def _fault(self, kind: str, host_ns: int, **fields) -> None:
        self.fault_counts[kind] += 1
        if len(self.faults) < MAX_FAULT_EVENTS:
            t = (host_ns - self.first_host_ns) / 1e9 if self.first_host_ns is not None else 0.0
            self.faults.append({"kind": kind, "host_time_s": round(t, 6), **fields})

    def add_error(self, err: P.ProtocolError, host_ns: int) -> None:
        if self.first_host_ns is None:
            self.first_host_ns = host_ns
        if not self._good_seen:
            self.sync_errors += 1
            return
        if self.complete:  # past the captured span (frames before STOP's ACK): not part of the run
            return
        self.bad_frames[err.kind] += 1
        self._fault("bad_frame", host_ns, error=err.kind, stream_offset=err.offset, detail=err.detail)

    def add_frame(self, frame: P.Frame, host_ns: int) -> None:
        if self.first_host_ns is None:
            self.first_host_ns = host_ns
        self.last_host_ns = host_ns
        self._good_seen = True
        if self._prev_seq is not None:
            d = P.seq_diff(frame.seq, self._prev_seq)
            if d == 0:
                self.duplicates += 1
                self._fault("duplicate", host_ns, seq=frame.seq)
                return
            if d >= P.SEQ_MODULO // 2:  # far backwards: the device restarted its numbering
                self.seq_restarts += 1
                self._fault("seq_restart", host_ns, seq_before=self._prev_seq, seq_after=frame.seq)
            elif d > 1 and not self.complete:
                self.lost_frames += d - 1
                self._missing += d - 1
                self._fault("lost_frames", host_ns, after_seq=self._prev_seq, count=d - 1)
        self._prev_seq = frame.seq
        self.frames += 1
        msg = frame.message
        kind = type(msg)
        if kind is not P.Telemetry:
            self.other_frames += 1
            if kind is P.Info:
                self.info = msg
                if msg.telemetry_rate_hz and self.control_rate_hz % msg.telemetry_rate_hz == 0:
                    self.decimation = self.control_rate_hz // msg.telemetry_rate_hz
            elif kind is P.Ack and not self.armed and msg.acked_msg_id == P.START and msg.acked_seq == self.start_seq:
                self.armed = True
                self._prev_raw_tick = None  # a new run: its ticks start again
                self._missing = 0
            return
        if not self.armed:
            return
        if self.complete:
            self.trimmed += 1
            return
        tick = msg.tick
        if self._prev_raw_tick is None:
            corrected = tick
            self.first_tick = tick
        else:
            step = ((tick - self._prev_raw_tick + (1 << 31)) % (1 << 32)) - (1 << 31)
            if self.decimation is None:  # no INFO: take the first clean step as the telemetry period
                self.decimation = step if step > 0 and self._missing == 0 else None
            decim = self.decimation or step
            consistent = step > 0 and decim > 0 and step % decim == 0 and step // decim <= self._missing + 1
            if consistent:
                corrected = self.last_tick + step
            else:
                expected = decim * (self._missing + 1)
                corrected = self.last_tick + expected
                self.time_jumps += 1
                # time_s: where on the repaired time base (trace.csv's) the jump was taken out
                self._fault("time_jump", host_ns, seq=frame.seq, tick_before=self._prev_raw_tick, tick_after=tick,
                            jump_ticks=step - expected, jump_s=(step - expected) / self.control_rate_hz,
                            time_s=corrected / self.control_rate_hz)
        self._prev_raw_tick = tick
        self._missing = 0
        if msg.status & P.ST_TX_OVERFLOW:
            self.device_overflows += 1
            self._fault("device_overflow", host_ns, seq=frame.seq)
        if self.duration_ticks is not None and corrected - self.first_tick >= self.duration_ticks:
            self.trimmed += 1
            self.complete = True
            return
        self.last_tick = corrected
        self.rows.append((frame.seq, tick, corrected, *msg[1:], host_ns))
        if self.duration_ticks is not None and corrected - self.first_tick >= self.duration_ticks - (self.decimation or 1):
            self.complete = True
        if msg.status & P.ST_DONE and not msg.status & P.ST_RUNNING:
            self.finished = True


def analyse(header: dict, records: list, duration_s: float | None = None,
            breaks: set[int] | frozenset[int] = frozenset()) -> tuple[LinkStats, int]:
    """Decode a capture's records again: (LinkStats, bytes of an unfinished frame at the end).

    breaks: indices of the records that follow a damaged span (DamagedSpan.next_record).
    The frame the decoder holds there cannot go on after the span (its next
    bytes were lost, unless the records lost carried none), so it ends there,
    one bad frame, and the next frame decodes on its own instead of joining it.
    """
    stats = LinkStats(duration_s if duration_s is not None else header.get("duration_s"))
    decoder = P.StreamDecoder()
    offset = 0  # stream bytes fed to the decoders before this one: error offsets stay the stream's
    last_rx_ns = 0
    for i, (direction, t_ns, data) in enumerate(records):
        if i in breaks:
            fed = decoder.bytes_fed
            # The 0x00 ends the frame held (whole if the span lost only its terminator); it is no stream byte.
            for item in decoder.feed(P.TERMINATOR) if decoder.pending_bytes else ():
                if isinstance(item, P.ProtocolError):
                    item.offset += offset
                    stats.add_error(item, last_rx_ns)
                else:
                    stats.add_frame(item, last_rx_ns)
            offset += fed
            decoder = P.StreamDecoder()
        if direction == DIR_NOTE:
            seq = _note(data).get("start_seq")
            if isinstance(seq, int) and not isinstance(seq, bool):
                stats.arm_on(seq)
            continue
        if direction != DIR_RX:
            continue
        last_rx_ns = t_ns
        for item in decoder.feed(data):
            if isinstance(item, P.ProtocolError):
                item.offset += offset
                stats.add_error(item, t_ns)
            else:
                stats.add_frame(item, t_ns)
    return stats, decoder.pending_bytes


def notes(records: list) -> dict:
    """The capture's notes merged (later ones win)."""
    out: dict = {}
    for direction, _, data in records:
        if direction == DIR_NOTE:
            out.update(_note(data))
    return out


def _note(data: bytes) -> dict:
    """A note record's JSON object; {} for one that is not (a TWINCAP1 file's damaged record)."""
    try:
        note = json.loads(data)
    except (ValueError, RecursionError):
        return {}
    return note if isinstance(note, dict) else {}


def estimate_drift_ppm(host_s: np.ndarray, device_s: np.ndarray) -> float | None:
    """The device clock's rate error against the host's, in ppm (positive: the device runs fast).

    Arrival times are late by a variable delay (USB polling, scheduling) and
    never early, so the earliest arrival in each of DRIFT_WINDOWS windows is
    the best estimate of the true offset there; the slope through those
    (Theil-Sen, robust to a few windows lifted by a stall) gives the rate.
    None for a capture shorter than DRIFT_MIN_SPAN_S.
    """
    if len(host_s) < 2 * DRIFT_WINDOWS or host_s[-1] - host_s[0] < DRIFT_MIN_SPAN_S:
        return None
    offset = host_s - device_s
    edges = np.linspace(host_s[0], host_s[-1], DRIFT_WINDOWS + 1)
    xs, ys = [], []
    for lo, hi in zip(edges[:-1], edges[1:]):
        sel = np.flatnonzero((host_s >= lo) & (host_s <= hi))
        if sel.size:
            k = sel[np.argmin(offset[sel])]
            xs.append(host_s[k])
            ys.append(offset[k])
    if len(xs) < 3:
        return None
    # Theil-Sen (median of the pairwise slopes): a stall of either side lifts a
    # few windows' minima, and must not tilt the line.
    x, y = np.asarray(xs), np.asarray(ys)
    i, j = np.triu_indices(len(x), k=1)
    slope = float(np.median((y[j] - y[i]) / (x[j] - x[i])))
    # offset = host - device = -drift * host + c
    return float(-slope * 1e6)


# ---- the run folder -----------------------------------------------------------------------------

def build_run(stats: LinkStats, header: dict, records: list, tail_bytes: int, cut_bytes: int, profile=None,
              imu_params: imu.ImuParams | None = None, axis: str = "pitch", T_BS: np.ndarray | None = None,
              drift_limit_ppm: float = 1000.0, damaged: list[DamagedSpan] | None = None,
              raw_format: str = "TWINCAP2"):
    """The run folder's content from an analysed capture: (meta, trace, telemetry, imu_log, profile columns).

    damaged: the spans of the capture file that read_capture skipped, each a "damaged_span" fault.
    """
    rate = stats.control_rate_hz
    rows = stats.rows
    cols = list(zip(*rows)) if rows else [()] * 14
    seq, tick_raw, tick, step, enc, cmd = (np.asarray(c, dtype=float) for c in cols[:6])
    counts = np.asarray(cols[6:12], dtype=np.int64).T.reshape(-1, 6)
    status = np.asarray(cols[12], dtype=np.int64)
    host_ns = np.asarray(cols[13], dtype=np.int64)
    info = stats.info
    time_s = tick / rate
    bits = info.encoder_bits if info is not None else 14
    step_index = np.where(step == 0xFFFF, np.nan, step)
    trace = {"time_s": time_s, "step_index": step_index, "encoder_rad": hwrun.encoder_rad(enc.astype(np.int64), bits),
             "command": cmd}
    profile_columns = None
    if profile is not None:
        table32 = np.asarray(profile.angle_rad, dtype=np.float32).astype(float)
        valid = np.isfinite(step_index) & (step_index < len(table32))
        target = np.full(len(time_s), np.nan)
        target[valid] = table32[step_index[valid].astype(int)]
        trace["target_rad"] = target
        trace["reference_rad"] = np.interp(time_s, profile.time_s, profile.angle_rad, left=np.nan, right=np.nan)
        profile_columns = profile.columns()
    telemetry = {"seq": seq.astype(np.int64), "tick": tick_raw.astype(np.int64), "time_s": time_s,
                 "step_index": step.astype(np.int64), "encoder_count": enc.astype(np.int64), "command": cmd,
                 **{f"{n}_count": counts[:, i] for i, n in enumerate(("gyro_x", "gyro_y", "gyro_z", "accel_x", "accel_y", "accel_z"))},
                 "status": status, "host_time_ns": host_ns}

    params = imu_params if imu_params is not None else imu.load_imu()
    if info is not None:
        params = dataclasses.replace(params, gyro_range_dps=info.gyro_range_dps, accel_range_g=info.accel_range_g,
                                         odr_hz=float(info.odr_hz), gyro_bandwidth_hz=float(info.gyro_bandwidth_hz),
                                         accel_bandwidth_hz=float(info.odr_hz) / max(info.accel_bandwidth_divisor, 1))
    fresh = (status & P.ST_IMU_FRESH).astype(bool) & ~(status & P.ST_IMU_ERROR).astype(bool)
    imu_log = None
    if fresh.any():
        ranges = np.array([P.status_ranges(int(s)) for s in status[fresh]])
        full = params.full_scale_counts
        scale = np.column_stack([np.radians(ranges[:, 0]) / full] * 3 + [ranges[:, 1] * imu.STANDARD_GRAVITY_M_S2 / full] * 3)
        raw = counts[fresh]
        imu_log = hwrun.ImuLog(np.rint(time_s[fresh] * 1e9).astype(np.int64), raw * scale, raw, params,
                               T_BS if T_BS is not None else np.eye(4))

    time_scale = float(info.time_scale) if info is not None and info.time_scale > 0 else 1.0
    drift = estimate_drift_ppm((host_ns - host_ns[0]) / 1e9, (tick - tick[0]) / rate / time_scale) if rows else None
    if drift is not None and abs(drift) > drift_limit_ppm:
        stats._fault("clock_drift", int(host_ns[-1]), drift_ppm=round(drift, 1), limit_ppm=drift_limit_ppm)
    end_notes = notes(records)
    end = end_notes.get("end", "unknown (no end note: the capture process was killed?)")
    if tail_bytes or cut_bytes:
        stats._fault("truncated_frame", int(host_ns[-1]) if rows else 0, bytes=tail_bytes + cut_bytes)
    damaged = damaged or []
    for span in damaged:  # host_time_s: where the last good record before the span was written
        t_ns = span.after_host_time_ns if span.after_host_time_ns is not None else (stats.first_host_ns or 0)
        stats._fault("damaged_span", t_ns, start_byte=span.start_byte, end_byte=span.end_byte, bytes=span.bytes,
                     records_lost=span.records_lost)
    if end == "disconnected":
        stats._fault("disconnect", int(host_ns[-1]) if rows else 0, detail=end_notes.get("detail", ""),
                     last_good_seq=int(seq[-1]) if rows else None)
    started = header.get("started_utc")
    capture = {
        "raw_file": "raw.cap",
        "port": header.get("port"),
        "started_utc": started,
        "duration_requested_s": header.get("duration_s"),
        "device_duration_s": round((tick[-1] - tick[0]) / rate + (stats.decimation or 0) / rate, 6) if rows else 0.0,
        "host_duration_s": round((host_ns[-1] - host_ns[0]) / 1e9, 6) if rows else 0.0,
        "end": end,
        "frames": stats.frames,
        "telemetry_frames": len(rows),
        "other_frames": stats.other_frames,
        "trimmed_frames": stats.trimmed,
        "bad_frames": stats.bad_total,
        "bad_frames_by_kind": dict(stats.bad_frames),
        "sync_errors": stats.sync_errors,
        "lost_frames": stats.lost_frames,
        "duplicate_frames": stats.duplicates,
        "seq_restarts": stats.seq_restarts,
        "time_jumps": stats.time_jumps,
        "device_overflows": stats.device_overflows,
        "truncated_tail_bytes": tail_bytes + cut_bytes,
        "raw_format": raw_format,
        # The capture file's bytes that held no record that checks (each span listed in faults, "damaged_span").
        "damaged_spans": len(damaged),
        "damaged_bytes": sum(span.bytes for span in damaged),
        "damaged_records_lost": sum(span.records_lost for span in damaged),
        # time_s = corrected tick / rate: the controller's cycle clock, the twin's (twin/runfolder/runs.py).
        "clock": {"drift_ppm": None if drift is None else round(drift, 1), "time_scale": time_scale,
                  "drift_limit_ppm": drift_limit_ppm, "time_base": runs.TIME_BASE_DEVICE_CYCLES},
        "retries": end_notes.get("retries"),
        "reconnects": reconnect_gaps(stats, records),  # capture --reconnect's gaps (also "reconnect" faults)
        "last_good_seq": int(seq[-1]) if rows else None,
        "imu_samples": int(fresh.sum()),
    }
    meta = {
        "source": "hardware",
        "axis": axis,
        "profile": header.get("profile"),
        "seed": header.get("seed"),
        # The uploaded table's length (a twin run of the same profile needs it; the trace runs on past it by the slip).
        "duration_s": float(profile.duration_s) if profile is not None else None,
        "control_rate_hz": rate,
        "trace_rate_hz": rate // stats.decimation if stats.decimation else None,
        "device": info._asdict() if info is not None else None,
        "capture": capture,
        "fault_counts": dict(stats.fault_counts),
        "faults": stats.faults,
        "faults_listed_max": MAX_FAULT_EVENTS,
        "imu": {"params": dataclasses.asdict(params) if imu_log is not None else None},
        "versions": runs.versions(),
        "git_revision": runs.git_revision(),
    }
    label = synthetic_label(info, header.get("label_synthetic"))
    if label is not None:
        meta["synthetic"] = label
    return meta, trace, telemetry, imu_log, profile_columns


def synthetic_label(info: P.Info | None, text: str | None) -> dict | None:
    """meta.json's "synthetic" entry of a capture, or None for a real rig.

    A virtual device says what it is in its INFO reply (device_kind
    DEVICE_VIRTUAL), so its captures are labelled whatever the user typed;
    --label-synthetic TEXT adds what INFO cannot carry (the perturbations the
    device was started with), and labels a capture whose INFO was lost.
    """
    virtual = info is not None and info.device_kind == P.DEVICE_VIRTUAL
    if not virtual and not text:
        return None
    label = {"note": "SYNTHETIC: captured from the virtual device (twin/hardware/virtual_device.py: the twin behind a pty), "
                     "not from the rig" if virtual else "SYNTHETIC: labelled so by --label-synthetic, not a real rig's log",
             "device": "virtual device (INFO device_kind DEVICE_VIRTUAL)" if virtual else "unknown (no INFO)"}
    if text:
        try:
            detail = json.loads(text)
        except ValueError:
            detail = text
        label["perturbations" if isinstance(detail, dict) else "label"] = detail
    return label


def convert(raw_path: str | Path, out: str | Path, duration_s: float | None = None, profile=None,
            imu_params_path=None, mount_path=None, axis: str | None = None, drift_limit_ppm: float = 1000.0,
            label_synthetic: str | None = None):
    """Decode a capture file into a run folder; returns (meta, stats).

    label_synthetic: --label-synthetic's text, in place of the one the capture's header holds.
    """
    raw = read_capture(raw_path)
    header, records, cut = raw.header, raw.records, raw.cut_bytes
    if label_synthetic is not None:
        header = {**header, "label_synthetic": label_synthetic}
    stats, tail = analyse(header, records, duration_s, breaks={span.next_record for span in raw.damaged})
    axis = axis or header.get("axis") or "pitch"
    meta, trace, telemetry, imu_log, profile_columns = build_run(
        stats, header, records, tail, cut, profile=profile, imu_params=imu.load_imu(imu_params_path), axis=axis,
        T_BS=hwrun.nominal_T_BS(axis, mount_path), drift_limit_ppm=drift_limit_ppm, damaged=raw.damaged,
        raw_format=raw.format)
    hwrun.write_hardware_run(out, meta, trace, profile_columns, telemetry, imu_log, copy_files={"raw.cap": Path(raw_path)})
    return meta, stats


# ---- command line -------------------------------------------------------------------------------

def parse_args(argv):
    parser = Parser(prog="python -m twin.capture", description=__doc__.splitlines()[0])
    parser.add_argument("--port", default=None, help="device path (/dev/ttyACM0, a pty) or pyserial URL")
    parser.add_argument("--out", required=True, help="run folder to write")
    parser.add_argument("--duration", type=float, default=None, help="device seconds of telemetry to keep (default: until the run ends)")
    parser.add_argument("--start", action="store_true", help="send START (and STOP at the end) instead of only listening")
    parser.add_argument("--loop", action="store_true", help="with --start: loop the profile")
    parser.add_argument("--profile", default=None, help="the profile uploaded (as for python -m twin.upload), for reference_rad, target_rad and profile.csv")
    parser.add_argument("--axis", default="pitch", help="pitch or roll: the profile's axis and the IMU mounting (default pitch)")
    parser.add_argument("--profile-duration", type=float, default=None, help="seconds of a named profile (as upload's --duration)")
    parser.add_argument("--seed", type=seed_arg, default=0, help="seed of a named irregular profile (default 0)")
    parser.add_argument("--raw", default=None, help="raw capture file (default OUT.cap beside the run folder)")
    parser.add_argument("--from-raw", default=None, help="convert this capture file instead of capturing")
    parser.add_argument("--idle-timeout", type=float, default=5.0, help="end when nothing arrives for this many seconds (default 5)")
    parser.add_argument("--reconnect", type=float, nargs="?", const=RECONNECT_DEFAULT_S, default=None, metavar="SECONDS",
                        help="on a disconnect, wait up to SECONDS (default %(const)g) for the port to come back, "
                             "and go on with the same run; without it a disconnect ends the capture")
    parser.add_argument("--drift-limit-ppm", type=float, default=1000.0, help="report a clock-drift fault beyond this (default 1000)")
    parser.add_argument("--timeout", type=float, default=DEFAULT_TIMEOUT_S, help=f"seconds to wait for each reply (default {DEFAULT_TIMEOUT_S})")
    parser.add_argument("--retries", type=int, default=DEFAULT_RETRIES, help=f"resends of an unanswered command (default {DEFAULT_RETRIES})")
    parser.add_argument("--imu-params", default=None, help="MAX21100 TOML for the count scale and sensor.yaml (default assets/params/imu.toml)")
    parser.add_argument("--mount-params", default=None, help="mount TOML for T_BS (default assets/params/mount.toml)")
    parser.add_argument("--label-synthetic", default=None, metavar="TEXT",
                        help="label the run SYNTHETIC in meta.json with TEXT (a JSON object: its perturbations); "
                             "a virtual device's captures are labelled without it")
    parser.add_argument("--quiet", action="store_true", help="no progress line")
    return parser.parse_args(argv)


def _load_profile(a):
    if a.profile is None:
        return None
    from twin.sea.profile import build_profile

    return build_profile(a.profile, a.axis, a.profile_duration, a.seed)


class Progress:
    """The progress line: one updating line on a terminal, else a line every 5 s."""

    def __init__(self, quiet: bool):
        self.quiet = quiet
        self.tty = sys.stderr.isatty()
        self._last_print = 0.0
        self._rate_mark = (time.monotonic(), 0)
        self.rate_hz = 0.0

    def show(self, stats: LinkStats, final: bool = False) -> None:
        now = time.monotonic()
        t0, n0 = self._rate_mark
        if now - t0 >= 1.0:
            self.rate_hz = (stats.telemetry_frames - n0) / (now - t0)
            self._rate_mark = (now, stats.telemetry_frames)
        if self.quiet or (not self.tty and not final and now - self._last_print < 5.0):
            return
        self._last_print = now
        line = (f"capture: {stats.device_span_s:7.2f} s  {stats.telemetry_frames} frames  {self.rate_hz:6.0f} /s  "
                f"crc/bad {stats.bad_total}  dropped {stats.lost_frames}  time jumps {stats.time_jumps}")
        if self.tty:
            print("\r" + line, end="\n" if final else "", file=sys.stderr, flush=True)
        else:
            print(line, file=sys.stderr, flush=True)


def check_args(a) -> None:
    if a.duration is not None and not (math.isfinite(a.duration) and a.duration > 0):
        raise InputError(f"--duration must be a positive number of seconds, got {a.duration}")
    if not a.idle_timeout > 0:
        raise InputError("--idle-timeout must be positive")
    if not a.timeout > 0 or a.retries < 0:
        raise InputError("--timeout must be positive and --retries not negative")
    if a.from_raw is None and a.port is None:
        raise InputError("give --port PORT to capture, or --from-raw FILE to convert")
    if a.loop and not a.start:
        raise InputError("--loop needs --start")
    if a.reconnect is not None and not (math.isfinite(a.reconnect) and a.reconnect > 0):
        raise InputError(f"--reconnect must be a positive number of seconds, got {a.reconnect}")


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


def main(argv: list[str] | None = None) -> int:
    a = parse_args(argv)
    check_args(a)
    from twin.sea.ship import check_axis

    check_axis(a.axis)
    out = check_out(a.out)  # before the port is touched
    prof = _load_profile(a)
    imu.load_imu(a.imu_params)  # refuse a bad file before touching the port
    if a.from_raw is not None:
        meta, stats = convert(a.from_raw, out, a.duration, prof, a.imu_params, a.mount_params, a.axis, a.drift_limit_ppm,
                              a.label_synthetic)
        report(out, meta)
        return 0
    raw_path = Path(a.raw) if a.raw else out.with_name(out.name + ".cap")
    port = open_port(a.port)
    try:
        port.reset_input_buffer()  # bytes from before this capture are not part of it
    except Exception:  # noqa: BLE001 - URLs without an input buffer (socket://) have nothing to flush
        pass
    header = {"port": a.port, "duration_s": a.duration, "profile": a.profile, "axis": a.axis, "seed": a.seed,
              "started_utc": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="milliseconds"),
              "host": "twin.capture", "protocol_version": P.PROTOCOL_VERSION, "label_synthetic": a.label_synthetic}
    writer = RawWriter(raw_path, header)
    stats = LinkStats(a.duration)
    resync = Resync(stats)

    def connect(port):
        c = DeviceClient(port, on_raw=lambda d, t: writer.write(DIR_RX, d, t), on_frame=resync.frame,
                         on_error=stats.add_error, timeout_s=a.timeout, retries=a.retries)
        c.on_sent = lambda f, t: writer.write(DIR_TX, f, t)
        return c

    client = connect(port)
    progress = Progress(a.quiet)
    end, detail, started, code = "duration", "", False, 0
    retries_before = 0  # resends on the connections before this one
    try:
        try:
            client.info()
        except DeviceRefused as e:
            writer.note(warning=str(e))
        except LinkError as e:
            if a.start or not client.connected:
                raise
            writer.note(warning=f"no INFO: {e}")
        if a.start:
            seq = client.next_seq()
            writer.note(start_seq=seq)
            stats.arm_on(seq)
            client.start(a.loop, seq=seq)
            started = True
        while True:
            client.protocol.lost.wait(0.1)
            progress.show(stats)
            if not client.connected:
                end, detail, code = "disconnected", str(client.protocol.lost_reason or "port closed"), EXIT_CUT_SHORT
                if a.reconnect is None:
                    break
                # The same port path, polled until it is back; the frames after the gap continue the run.
                writer.note(reconnect={"event": "lost", "detail": detail})
                client.close()
                if not a.quiet:
                    print(f"\ncapture: the port went away ({detail}); waiting up to {a.reconnect:g} s for it",
                          file=sys.stderr, flush=True)
                back = wait_for_port(a.port, a.reconnect)
                if back is None:
                    writer.note(reconnect={"event": "gave_up", "waited_s": a.reconnect})
                    detail += f"; the port did not come back within {a.reconnect:g} s"
                    break
                writer.note(reconnect={"event": "reopened"})
                retries_before += client.retries_used
                resync.expect()
                client = connect(back)
                end, detail, code = "duration", "", 0
                continue
            if resync.broken:
                end, detail, code = "device_restarted", resync.broken, EXIT_CUT_SHORT
                break
            if stats.complete:
                end = "duration"
                break
            if stats.finished and not a.loop:
                end = "finished"
                break
            if time.monotonic() - client.protocol.last_rx_monotonic > a.idle_timeout:
                end, detail, code = "silent", f"nothing received for {a.idle_timeout:g} s", EXIT_CUT_SHORT
                break
    except KeyboardInterrupt:
        end = "interrupted"
    except LinkError as e:
        end, detail, code = "device_error", str(e), EXIT_DEVICE
    finally:
        if started and client.connected:
            try:
                client.stop()
            except LinkError:
                pass
        retries = retries_before + client.retries_used
        client.close()
        writer.note(end=end, detail=detail, retries=retries)
        writer.close()
    progress.show(stats, final=True)
    if code == EXIT_DEVICE and stats.telemetry_frames == 0:
        print(f"capture: {detail}; the raw capture is in {raw_path}", file=sys.stderr)
        return code
    meta, stats = convert(raw_path, out, a.duration, prof, a.imu_params, a.mount_params, a.axis, a.drift_limit_ppm)
    raw_path.unlink()  # it now lives in the run folder as raw.cap
    report(out, meta)
    if end == "disconnected":
        print(f"capture: the device disconnected ({detail}) after {meta['capture']['device_duration_s']:.3f} s of "
              f"device time; {out} holds the {meta['capture']['telemetry_frames']} frames received, up to the last "
              f"good one (seq {meta['capture']['last_good_seq']})", file=sys.stderr)
    elif end == "silent":
        print(f"capture: the device went silent ({detail}); {out} holds what was received", file=sys.stderr)
    elif end == "device_restarted":
        print(f"capture: {detail}; {out} holds what was received", file=sys.stderr)
    elif code == EXIT_DEVICE:
        print(f"capture: {detail}", file=sys.stderr)
    for g in meta["capture"].get("reconnects") or []:
        if g["port_back_utc"] is None:
            continue  # the one that did not come back: said above
        lost = "?" if g["frames_lost"] is None else g["frames_lost"]
        print(f"capture: reconnected after {g['port_down_s']} s without the port; {lost} frames lost "
              f"({g['device_gap_s']} s of device time)", file=sys.stderr)
    return code


def report(out: Path, meta: dict) -> None:
    c = meta["capture"]
    if meta.get("synthetic"):
        print(f"SYNTHETIC run: {meta['synthetic']['note']}")
    print(f"wrote {out}  ({c['telemetry_frames']} telemetry frames over {c['device_duration_s']:.3f} s of device time, "
          f"end: {c['end']})")
    counts = meta["fault_counts"]
    if counts:
        print("faults seen: " + ", ".join(f"{k} {v}" for k, v in sorted(counts.items())))
    else:
        print("faults seen: none")
    drift = c["clock"]["drift_ppm"]
    if drift is not None:
        print(f"device clock against the host: {drift:+.0f} ppm")
    if c.get("damaged_spans"):
        spans = [f for f in meta["faults"] if f["kind"] == "damaged_span"]
        shown = ", ".join(f"{f['start_byte']}-{f['end_byte']}" for f in spans[:3]) + (", ..." if len(spans) > 3 else "")
        what = (f"{c['damaged_spans']} damaged span(s) of the raw file, {c['damaged_bytes']} bytes "
                f"({c['damaged_records_lost']} records) skipped")
        print(f"raw file damage: {what}, at bytes {shown}; every record that checks was kept")
        print(f"capture: warning: {what}; the rest was read (meta.json lists the spans)", file=sys.stderr)
