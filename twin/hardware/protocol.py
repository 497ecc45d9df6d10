"""The host <-> device serial protocol: pure encode/decode, no I/O (firmware/PROTOCOL.md).

A frame on the wire is ``COBS(packet) 0x00``; a packet is::

    version u8 | msg_id u8 | seq u16 | payload (0..248 bytes) | crc u16

little-endian throughout, the CRC being CRC-16/CCITT-FALSE over every packet
byte before it. firmware/PROTOCOL.md is the reference for both sides (the C
firmware follows it); tests/vectors/protocol_vectors.json holds the exact bytes
both must produce.

Messages are NamedTuples (cheap to build: the host decodes 1,000 telemetry
frames a second per device, and far more when converting a capture):

    encode_frame(Start(loop=False), seq=7)   -> wire bytes, terminator included
    decode_frame(wire[:-1])                  -> Frame(version, msg_id, seq, message)
    StreamDecoder().feed(chunk)              -> [Frame | ProtocolError, ...]

Every decoding failure is a :class:`ProtocolError` (with a ``kind`` from
ERROR_KINDS); the decoders raise nothing else, whatever the input (a
hypothesis fuzz test holds them to that).
"""

from __future__ import annotations

import binascii
import struct
from typing import NamedTuple
from twin.hardware.framing import CRC_INIT, ProtocolError, cobs_decode, cobs_encode, crc16

PROTOCOL_VERSION = 1
HEADER_BYTES = 4  # version, msg_id, seq
CRC_BYTES = 2
MAX_PAYLOAD_BYTES = 248
# 254 bytes: a packet of up to 254 bytes COBS-encodes to at most 255, so a whole
# frame with its terminator fits a 256-byte buffer on the microcontroller.
MAX_PACKET_BYTES = HEADER_BYTES + MAX_PAYLOAD_BYTES + CRC_BYTES
MAX_ENCODED_BYTES = MAX_PACKET_BYTES + 1
MIN_PACKET_BYTES = HEADER_BYTES + CRC_BYTES
TERMINATOR = b"\x00"
SEQ_MODULO = 1 << 16

MAX_PROFILE_CHUNK_POINTS = 60  # 3 + 60 * 4 = 243 payload bytes
MAX_TABLE_POINTS = 0xFFFF  # PROFILE_BEGIN's n_points is a u16
MAX_GAIN_POINTS = 20  # paper, section V: "both Kp and Ki have 20 points"
MIN_GAIN_POINTS = 2

# ---- message ids ----------------------------------------------------------------
# host -> device: 0x01..0x7F; device -> host: 0x80..0xFF.
GET_INFO = 0x01
START = 0x02
STOP = 0x03
PROFILE_BEGIN = 0x04
PROFILE_CHUNK = 0x05
PROFILE_END = 0x06
SET_GAINS = 0x07
SET_THRESHOLDS = 0x08
SET_IMU = 0x09
SET_TELEMETRY = 0x0A
INJECT_FAULT = 0x30  # the virtual device only; firmware answers NACK NOT_SUPPORTED
ACK = 0x80
NACK = 0x81
TELEMETRY = 0x82
INFO = 0x83

# ---- NACK reasons -------------------------------------------------------------------
UNKNOWN_MESSAGE = 1
BAD_LENGTH = 2
BAD_VALUE = 3
BUSY = 4
NO_PROFILE = 5
OUT_OF_ORDER = 6
TOO_LONG = 7
CHECKSUM = 8
VERSION = 9
NOT_SUPPORTED = 10
NACK_REASONS = {
    UNKNOWN_MESSAGE: "unknown message id",
    BAD_LENGTH: "payload length wrong for the message",
    BAD_VALUE: "a value is out of range",
    BUSY: "the device is running a profile (stop it first)",
    NO_PROFILE: "no complete profile is loaded",
    OUT_OF_ORDER: "profile chunk or end out of order",
    TOO_LONG: "the profile exceeds the device's table capacity",
    CHECKSUM: "profile checksum mismatch",
    VERSION: "unsupported protocol version",
    NOT_SUPPORTED: "not supported by this device",
}

# ---- telemetry status flags (u16) ------------------------------------------------------
ST_RUNNING = 1 << 0  # the sequence controller is running
ST_PROFILE_LOADED = 1 << 1  # a complete, checked table is loaded
ST_DONE = 1 << 2  # the profile ran to its end (cleared by START)
ST_SATURATED = 1 << 3  # |mc| hit the command limit in some cycle since the previous telemetry frame
ST_IMU_FRESH = 1 << 4  # the six counts are a new sample since the previous telemetry frame
ST_SLIP = 1 << 5  # the sequence is behind the clock (a step waited for its error threshold)
ST_LOOP = 1 << 6  # the profile restarts at its end
ST_IMU_ERROR = 1 << 7  # the IMU read failed: the counts are stale
ST_GYRO_RANGE_SHIFT = 8  # bits 8-9: gyro range code, 0..3 = 250/500/1000/2000 dps
ST_ACCEL_RANGE_SHIFT = 10  # bits 10-11: accelerometer range code, 0..3 = 2/4/8/16 g
ST_ENCODER_ERROR = 1 << 12  # the AS5048A flagged an error (parity, CORDIC overflow)
ST_TX_OVERFLOW = 1 << 13  # the device dropped frames it could not queue since the previous frame
GYRO_RANGE_CODES_DPS = (250, 500, 1000, 2000)
ACCEL_RANGE_CODES_G = (2, 4, 8, 16)

# ---- INJECT_FAULT kinds -------------------------------------------------------------------
FAULT_CORRUPT = 1  # corrupt one byte in each of the next `count` frames
FAULT_DROP = 2  # drop the next `count` frames (their seq numbers are used up)
FAULT_DISCONNECT = 3  # drain, send half a frame, close the port
FAULT_CLOCK_DRIFT = 4  # the device clock runs `value` ppm fast (negative: slow)
FAULT_TIME_OFFSET = 5  # the tick counter jumps by `value` seconds
FAULT_KINDS = (FAULT_CORRUPT, FAULT_DROP, FAULT_DISCONNECT, FAULT_CLOCK_DRIFT, FAULT_TIME_OFFSET)

DEVICE_HARDWARE = 0
DEVICE_VIRTUAL = 1

# ---- messages ----------------------------------------------------------------------------

class GetInfo(NamedTuple):
    """Ask for the device's INFO (its reply in place of an ACK)."""


class Start(NamedTuple):
    """Start the loaded profile from step 0; the tick counter restarts at 0.

    loop : restart at step 0 after the last step (firmware behaviour, paper
    Alg. 1 lines 31-34) instead of stopping with ST_DONE.
    """

    loop: bool = False


class Stop(NamedTuple):
    """Stop the controller; the motor command goes to 0."""


class ProfileBegin(NamedTuple):
    """Announce a table of n_points targets, one every step_period_us (10000)."""

    n_points: int
    step_period_us: int = 10000


class ProfileChunk(NamedTuple):
    """Table entries offset .. offset + len(angles_rad) - 1 (float32 on the wire)."""

    offset: int
    angles_rad: tuple[float, ...]


class ProfileEnd(NamedTuple):
    """Close the upload: n_points again and the CRC-16 of the table's float32 bytes."""

    n_points: int
    table_crc: int


class SetGains(NamedTuple):
    """The gain table of Algorithm 2: speeds in rad/s, Kp per rad, Ki per rad s."""

    speeds_rad_s: tuple[float, ...]
    kp_per_rad: tuple[float, ...]
    ki_per_rad_s: tuple[float, ...]


class SetThresholds(NamedTuple):
    """er_th, v_th, mu1, mu2 and the |mc| bound (controller.toml)."""

    error_threshold_rad: float
    velocity_threshold_rad_s: float
    mu1: float
    mu2: float
    command_limit: float


class SetImu(NamedTuple):
    """MAX21100 settings: ranges, output data rate and the two low-pass settings."""

    gyro_range_dps: int
    accel_range_g: int
    odr_hz: float
    gyro_bandwidth_hz: float
    accel_bandwidth_divisor: int


class SetTelemetry(NamedTuple):
    """Telemetry rate (must divide the 10 kHz control rate); stream_idle: also while stopped."""

    rate_hz: int
    stream_idle: bool = False


class InjectFault(NamedTuple):
    """Virtual device only: inject a fault (FAULT_* kind, count, value)."""

    kind: int
    count: int = 1
    value: float = 0.0


class Ack(NamedTuple):
    """The command (acked_seq, acked_msg_id) was accepted and done."""

    acked_seq: int
    acked_msg_id: int


class Nack(NamedTuple):
    """The command was refused: reason (NACK_REASONS) and a reason-specific detail."""

    acked_seq: int
    acked_msg_id: int
    reason: int
    detail: int = 0

    def describe(self) -> str:
        """One line: the reason in words with its detail."""
        text = NACK_REASONS.get(self.reason, f"reason code {self.reason}")
        return f"{text} (detail {self.detail})" if self.detail else text


class Telemetry(NamedTuple):
    """One telemetry sample, taken in control cycle `tick` (10 kHz, since START).

    encoder_count: the AS5048A's 14-bit register (0..16383); command: mc of that
    cycle (normalised units, float32); the six MAX21100 register counts (int16);
    status: the ST_* flags.
    """

    tick: int
    step_index: int
    encoder_count: int
    command: float
    gyro_x_count: int
    gyro_y_count: int
    gyro_z_count: int
    accel_x_count: int
    accel_y_count: int
    accel_z_count: int
    status: int


class Info(NamedTuple):
    """The device's description and settings: its reply to GET_INFO."""

    acked_seq: int
    protocol_version: int
    device_kind: int
    firmware_major: int
    firmware_minor: int
    firmware_patch: int
    encoder_bits: int
    control_rate_hz: int
    telemetry_rate_hz: int
    telemetry_flags: int
    table_capacity: int
    table_points: int
    status: int
    gyro_range_dps: int
    accel_range_g: int
    odr_hz: float
    gyro_bandwidth_hz: float
    accel_bandwidth_divisor: int
    time_scale: float


class Frame(NamedTuple):
    """A decoded frame: header fields and the message."""

    version: int
    msg_id: int
    seq: int
    message: NamedTuple


# ---- payload layouts -----------------------------------------------------------------------------

_TELEMETRY = struct.Struct("<IHHf6hH")  # 26 bytes
_INFO = struct.Struct("<HBBBBBBIHBHHHHBffBf")  # 37 bytes
_ACK = struct.Struct("<HB")
_NACK = struct.Struct("<HBBH")
_START = struct.Struct("<B")
_PROFILE_BEGIN = struct.Struct("<HH")
_PROFILE_CHUNK_HEAD = struct.Struct("<HB")
_PROFILE_END = struct.Struct("<HH")
_THRESHOLDS = struct.Struct("<5f")
_SET_IMU = struct.Struct("<HBffB")
_SET_TELEMETRY = struct.Struct("<HB")
_INJECT_FAULT = struct.Struct("<BHf")
_HEADER = struct.Struct("<BBH")

# The payload length of each fixed-size message, for the 'length' check.
FIXED_LENGTHS = {
    GET_INFO: 0, START: _START.size, STOP: 0, PROFILE_BEGIN: _PROFILE_BEGIN.size,
    PROFILE_END: _PROFILE_END.size, SET_THRESHOLDS: _THRESHOLDS.size, SET_IMU: _SET_IMU.size,
    SET_TELEMETRY: _SET_TELEMETRY.size, INJECT_FAULT: _INJECT_FAULT.size, ACK: _ACK.size,
    NACK: _NACK.size, TELEMETRY: _TELEMETRY.size, INFO: _INFO.size,
}

MESSAGE_IDS = {
    GetInfo: GET_INFO, Start: START, Stop: STOP, ProfileBegin: PROFILE_BEGIN, ProfileChunk: PROFILE_CHUNK,
    ProfileEnd: PROFILE_END, SetGains: SET_GAINS, SetThresholds: SET_THRESHOLDS, SetImu: SET_IMU,
    SetTelemetry: SET_TELEMETRY, InjectFault: INJECT_FAULT, Ack: ACK, Nack: NACK, Telemetry: TELEMETRY,
    Info: INFO,
}
MESSAGE_TYPES = {v: k for k, v in MESSAGE_IDS.items()}
COMMAND_IDS = frozenset(i for i in MESSAGE_TYPES if i < 0x80)


def table_crc(angles_rad) -> int:
    """PROFILE_END's checksum: CRC-16/CCITT-FALSE of the table as float32 little-endian bytes."""
    values = list(angles_rad)
    return crc16(struct.pack(f"<{len(values)}f", *values))


def encode_payload(message: NamedTuple) -> bytes:
    """The payload bytes of a message (no header, no CRC).

    Raises
    ------
    ValueError
        A field does not fit its wire type (e.g. 21 gain points, a negative count).
    """
    try:
        return _encode_payload(message)
    except struct.error as e:
        raise ValueError(f"{type(message).__name__}: {e}") from None


def _encode_payload(m: NamedTuple) -> bytes:
    t = type(m)
    if t is Telemetry:
        return _TELEMETRY.pack(*m)
    if t in (GetInfo, Stop):
        return b""
    if t is Start:
        return _START.pack(1 if m.loop else 0)
    if t is ProfileBegin:
        return _PROFILE_BEGIN.pack(m.n_points, m.step_period_us)
    if t is ProfileChunk:
        n = len(m.angles_rad)
        if not 1 <= n <= MAX_PROFILE_CHUNK_POINTS:
            raise ValueError(f"ProfileChunk: 1..{MAX_PROFILE_CHUNK_POINTS} points per chunk, got {n}")
        return _PROFILE_CHUNK_HEAD.pack(m.offset, n) + struct.pack(f"<{n}f", *m.angles_rad)
    if t is ProfileEnd:
        return _PROFILE_END.pack(m.n_points, m.table_crc)
    if t is SetGains:
        n = len(m.speeds_rad_s)
        if not (len(m.kp_per_rad) == len(m.ki_per_rad_s) == n) or not 1 <= n <= MAX_GAIN_POINTS:
            raise ValueError(f"SetGains: 1..{MAX_GAIN_POINTS} points with equal lengths, got {n}, {len(m.kp_per_rad)}, {len(m.ki_per_rad_s)}")
        flat = [x for point in zip(m.speeds_rad_s, m.kp_per_rad, m.ki_per_rad_s) for x in point]
        return bytes([n]) + struct.pack(f"<{3 * n}f", *flat)
    if t is SetThresholds:
        return _THRESHOLDS.pack(*m)
    if t is SetImu:
        return _SET_IMU.pack(*m)
    if t is SetTelemetry:
        return _SET_TELEMETRY.pack(m.rate_hz, 1 if m.stream_idle else 0)
    if t is InjectFault:
        return _INJECT_FAULT.pack(*m)
    if t is Ack:
        return _ACK.pack(*m)
    if t is Nack:
        return _NACK.pack(*m)
    if t is Info:
        return _INFO.pack(*m)
    raise ValueError(f"not a protocol message: {m!r}")


def encode_packet(message: NamedTuple, seq: int, version: int = PROTOCOL_VERSION) -> bytes:
    """Header, payload and CRC (before COBS)."""
    payload = encode_payload(message)
    if len(payload) > MAX_PAYLOAD_BYTES:
        raise ValueError(f"payload of {len(payload)} bytes exceeds {MAX_PAYLOAD_BYTES}")
    body = _HEADER.pack(version, MESSAGE_IDS[type(message)], seq % SEQ_MODULO) + payload
    return body + struct.pack("<H", crc16(body))


def encode_frame(message: NamedTuple, seq: int, version: int = PROTOCOL_VERSION) -> bytes:
    """The bytes to write: COBS(packet) followed by the 0x00 terminator."""
    return cobs_encode(encode_packet(message, seq, version)) + TERMINATOR


def _decode_payload(msg_id: int, p: bytes) -> NamedTuple:
    n = len(p)
    if msg_id == TELEMETRY:
        if n != 26:
            raise ProtocolError("length", f"TELEMETRY payload is {n} bytes, expected 26")
        return Telemetry._make(_TELEMETRY.unpack(p))
    fixed = FIXED_LENGTHS.get(msg_id)
    if fixed is not None and n != fixed:
        raise ProtocolError("length", f"msg 0x{msg_id:02X} payload is {n} bytes, expected {fixed}")
    if msg_id == ACK:
        return Ack._make(_ACK.unpack(p))
    if msg_id == NACK:
        return Nack._make(_NACK.unpack(p))
    if msg_id == INFO:
        return Info._make(_INFO.unpack(p))
    if msg_id == GET_INFO:
        return GetInfo()
    if msg_id == STOP:
        return Stop()
    if msg_id == START:
        return Start(loop=bool(p[0] & 1))
    if msg_id == PROFILE_BEGIN:
        return ProfileBegin._make(_PROFILE_BEGIN.unpack(p))
    if msg_id == PROFILE_END:
        return ProfileEnd._make(_PROFILE_END.unpack(p))
    if msg_id == SET_THRESHOLDS:
        return SetThresholds._make(_THRESHOLDS.unpack(p))
    if msg_id == SET_IMU:
        return SetImu._make(_SET_IMU.unpack(p))
    if msg_id == SET_TELEMETRY:
        rate, flags = _SET_TELEMETRY.unpack(p)
        return SetTelemetry(rate, bool(flags & 1))
    if msg_id == INJECT_FAULT:
        return InjectFault._make(_INJECT_FAULT.unpack(p))
    if msg_id == PROFILE_CHUNK:
        if n < 3:
            raise ProtocolError("length", f"PROFILE_CHUNK payload is {n} bytes, expected at least 3")
        offset, count = _PROFILE_CHUNK_HEAD.unpack_from(p)
        if not 1 <= count <= MAX_PROFILE_CHUNK_POINTS or n != 3 + 4 * count:
            raise ProtocolError("length", f"PROFILE_CHUNK of {count} points has {n} payload bytes")
        return ProfileChunk(offset, struct.unpack_from(f"<{count}f", p, 3))
    if msg_id == SET_GAINS:
        count = p[0] if n else 0
        if not 1 <= count <= MAX_GAIN_POINTS or n != 1 + 12 * count:
            raise ProtocolError("length", f"SET_GAINS of {count} points has {n} payload bytes")
        flat = struct.unpack_from(f"<{3 * count}f", p, 1)
        return SetGains(flat[0::3], flat[1::3], flat[2::3])
    raise ProtocolError("unknown_message", f"msg_id 0x{msg_id:02X}")


def decode_packet(packet: bytes) -> Frame:
    """Check and parse a packet (COBS already removed).

    Raises
    ------
    ProtocolError
        'too_short', 'too_long', 'crc', 'version', 'unknown_message' or 'length'.
    """
    n = len(packet)
    if n < MIN_PACKET_BYTES:
        raise ProtocolError("too_short", f"{n} bytes, a packet has at least {MIN_PACKET_BYTES}")
    if n > MAX_PACKET_BYTES:
        raise ProtocolError("too_long", f"{n} bytes, a packet has at most {MAX_PACKET_BYTES}")
    received = packet[-2] | (packet[-1] << 8)
    computed = binascii.crc_hqx(packet[:-2], CRC_INIT)
    if received != computed:
        raise ProtocolError("crc", f"received 0x{received:04X}, computed 0x{computed:04X}")
    version, msg_id, seq = packet[0], packet[1], packet[2] | (packet[3] << 8)
    if version != PROTOCOL_VERSION:
        raise ProtocolError("version", f"version {version}, this host speaks {PROTOCOL_VERSION}")
    return Frame(version, msg_id, seq, _decode_payload(msg_id, packet[4:-2]))


def decode_frame(frame: bytes) -> Frame:
    """Decode one frame as split off the stream (the bytes between two 0x00, terminator excluded).

    Raises
    ------
    ProtocolError
        Whatever is wrong with it (see ProtocolError.kind); nothing else.
    """
    if len(frame) > MAX_ENCODED_BYTES:
        raise ProtocolError("too_long", f"{len(frame)} encoded bytes, at most {MAX_ENCODED_BYTES}")
    return decode_packet(cobs_decode(frame))


class StreamDecoder:
    """Split a byte stream on 0x00 and decode each frame; resynchronises on the next 0x00.

    Pure (no I/O, no threads): feed it whatever the port gave, in any pieces.
    Empty frames (0x00 0x00) are skipped silently, so a sender may send a 0x00
    first to end any garbage the receiver holds. Bytes running past
    MAX_ENCODED_BYTES without a terminator give one 'too_long' error, then are
    discarded up to the next 0x00, so a stuck line cannot grow the buffer.

    Attributes
    ----------
    bytes_fed : int
        Bytes consumed so far; ProtocolError.offset counts from the first.
    frames, errors : int
        Counts of decoded frames and of errors.
    """

    def __init__(self) -> None:
        self._buf = b""
        self._discarding = False
        self._buf_start = 0  # stream offset of self._buf[0]
        self.bytes_fed = 0
        self.frames = 0
        self.errors = 0

    @property
    def pending_bytes(self) -> int:
        """Bytes of an unfinished frame held (not yet terminated)."""
        return len(self._buf)

    def feed(self, data: bytes) -> list:
        """Decode every frame completed by `data`.

        Returns
        -------
        list of Frame or ProtocolError
            In stream order; an error's ``offset`` is its frame's first byte.
        """
        out: list = []
        start = self.bytes_fed
        self.bytes_fed += len(data)
        if self._discarding:
            z = data.find(0)
            if z < 0:
                return out
            self._discarding = False
            self._buf_start = start + z + 1
            data = data[z + 1 :]
        buf = self._buf + data if self._buf else bytes(data)
        parts = buf.split(b"\x00")
        pos = self._buf_start
        decode = decode_frame
        for part in parts[:-1]:
            n = len(part)
            if n:
                try:
                    out.append(decode(part))
                    self.frames += 1
                except ProtocolError as e:
                    e.offset = pos
                    out.append(e)
                    self.errors += 1
            pos += n + 1
        rest = parts[-1]
        if len(rest) > MAX_ENCODED_BYTES:
            out.append(ProtocolError("too_long", f"over {MAX_ENCODED_BYTES} bytes without a terminator", offset=pos))
            self.errors += 1
            self._discarding = True
            pos += len(rest)
            rest = b""
        self._buf = rest
        self._buf_start = pos
        return out


def seq_diff(new: int, old: int) -> int:
    """Frames from seq `old` to seq `new`, modulo 2^16 (1: consecutive, 0: a repeat)."""
    return (new - old) % SEQ_MODULO


def status_ranges(status: int) -> tuple[int, int]:
    """(gyro range dps, accelerometer range g) from a telemetry status word."""
    return (GYRO_RANGE_CODES_DPS[(status >> ST_GYRO_RANGE_SHIFT) & 3],
            ACCEL_RANGE_CODES_G[(status >> ST_ACCEL_RANGE_SHIFT) & 3])


def range_bits(gyro_range_dps: int, accel_range_g: int) -> int:
    """The status word's range bits for the given ranges."""
    return (GYRO_RANGE_CODES_DPS.index(gyro_range_dps) << ST_GYRO_RANGE_SHIFT
            | ACCEL_RANGE_CODES_G.index(accel_range_g) << ST_ACCEL_RANGE_SHIFT)
