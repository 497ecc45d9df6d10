"""What a capture's stream says: frames, rates, gaps, bad frames, time jumps and the device clock's drift, counted as the bytes arrive (numerics, no I/O)."""

from __future__ import annotations

import collections
import json
import numpy as np
from twin.hardware import protocol as P
from twin.rig.controller import CONTROL_RATE_HZ
from twin.hardware.capfile import DIR_NOTE, DIR_RX


MAX_FAULT_EVENTS = 1000  # per capture, in meta.json; the counts are always complete
DRIFT_MIN_SPAN_S = 1.0  # shorter captures give no drift estimate
DRIFT_WINDOWS = 20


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
