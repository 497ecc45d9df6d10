"""The raw capture file (TWINCAP2): every byte the port gave, framed with a sync marker and CRC-32s, written as it arrives and read back with resynchronisation.

The format (all integers little-endian)::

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

import dataclasses
import json
import math
import os
import struct
import threading
import time
import zlib
from pathlib import Path
from twin.errors import InputError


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
