"""The protocol's encoder and decoder: test vectors, hand-built bytes, COBS, CRC, resync, fuzzing."""

import binascii
import json
import struct
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from twin.hardware import framing
from twin.hardware import protocol as P

VECTORS = Path(__file__).parent / "vectors" / "protocol_vectors.json"
FUZZ = settings(max_examples=10_000, deadline=None, database=None, suppress_health_check=[HealthCheck.too_slow])


@pytest.fixture(scope="module")
def vectors():
    return json.loads(VECTORS.read_text())


def test_vectors_file_is_current():
    from _tools import load_tool

    assert json.loads(VECTORS.read_text()) == load_tool("protocol_vectors").build(), "run python tools/protocol_vectors.py"


def test_crc_is_ccitt_false(vectors):
    assert P.crc16(b"123456789") == 0x29B1  # the catalogue's check value
    for v in vectors["crc16_ccitt_false"]:
        data = bytes.fromhex(v["data_hex"])
        assert P.crc16(data) == v["crc"] == _crc_bitwise(data)


def _crc_bitwise(data: bytes) -> int:
    """The C reference loop of PROTOCOL.md, in Python."""
    crc = 0xFFFF
    for b in data:
        crc ^= b << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) & 0xFFFF if crc & 0x8000 else (crc << 1) & 0xFFFF
    return crc


def test_cobs_examples_and_vectors(vectors):
    # Wikipedia's examples of the canonical encoding.
    assert P.cobs_encode(b"\x00") == b"\x01\x01"
    assert P.cobs_encode(b"\x11\x22\x00\x33") == b"\x03\x11\x22\x02\x33"
    assert P.cobs_encode(bytes(range(1, 255))) == b"\xff" + bytes(range(1, 255))
    assert P.cobs_encode(bytes(range(1, 256))) == b"\xff" + bytes(range(1, 255)) + b"\x02\xff"
    # The non-canonical trailing 0x01 after a full block decodes the same.
    assert P.cobs_decode(b"\xff" + bytes(range(1, 255)) + b"\x01") == bytes(range(1, 255))
    for v in vectors["cobs"]:
        raw, enc = bytes.fromhex(v["raw_hex"]), bytes.fromhex(v["encoded_hex"])
        assert P.cobs_encode(raw) == enc and 0 not in enc
        assert P.cobs_decode(enc) == raw


@given(st.binary(max_size=600))
@settings(max_examples=500, deadline=None, database=None)
def test_cobs_round_trip(data):
    enc = P.cobs_encode(data)
    assert 0 not in enc and len(enc) <= len(data) + 1 + len(data) // 254
    assert P.cobs_decode(enc) == data


def test_frames_encode_and_decode_exactly(vectors):
    for v in vectors["frames"]:
        cls = getattr(P, v["message"])
        fields = {k: tuple(x) if isinstance(x, list) else x for k, x in v["fields"].items()}
        msg = cls(**fields)
        assert P.encode_packet(msg, v["seq"]).hex() == v["packet_hex"], v["name"]
        frame = P.encode_frame(msg, v["seq"])
        assert frame.hex() == v["frame_hex"], v["name"]
        decoded = P.decode_frame(frame[:-1])
        assert decoded == P.Frame(1, v["msg_id"], v["seq"], msg), v["name"]
        assert len(frame) <= P.MAX_ENCODED_BYTES + 1


def test_telemetry_bytes_built_by_hand():
    """The layout of PROTOCOL.md section 5, written out without the codec's Struct."""
    msg = P.Telemetry(123456, 17, 8191, -0.5, 1, -2, 300, -32768, 32767, 16384, 0x0013)
    payload = (struct.pack("<I", 123456) + struct.pack("<H", 17) + struct.pack("<H", 8191) + struct.pack("<f", -0.5)
               + b"".join(struct.pack("<h", c) for c in (1, -2, 300, -32768, 32767, 16384)) + struct.pack("<H", 0x13))
    body = bytes([1, 0x82, 0xFF, 0xFF]) + payload
    packet = body + binascii.crc_hqx(body, 0xFFFF).to_bytes(2, "little")
    assert P.encode_packet(msg, 0xFFFF) == packet
    assert P.encode_frame(msg, 0xFFFF) == P.cobs_encode(packet) + b"\x00"
    assert len(payload) == 26 and len(P.encode_frame(msg, 0)) == 34  # PROTOCOL.md section 9


def test_profile_table_crc(vectors):
    for v in vectors["table_crc"]:
        assert P.table_crc(v["angles_rad"]) == v["crc"] == P.crc16(struct.pack("<3f", *v["angles_rad"]))


def test_invalid_frames_give_their_error(vectors):
    for v in vectors["invalid_frames"]:
        with pytest.raises(P.ProtocolError) as e:
            P.decode_frame(bytes.fromhex(v["frame_hex"]))
        assert e.value.kind == v["error"], v["name"]
        assert e.value.kind in framing.ERROR_KINDS


def test_stream_resynchronises(vectors):
    out = P.StreamDecoder().feed(bytes.fromhex(vectors["stream"]["bytes_hex"]))
    got = [f"error:{x.kind}" if isinstance(x, P.ProtocolError) else f"frame:{type(x.message).__name__.lower()}" for x in out]
    assert got == vectors["stream"]["expect"]


def test_stream_any_split_gives_the_same_frames():
    frames = [P.encode_frame(P.Telemetry(10 * i, i, i, 0.25 * i, 0, 0, 0, 0, 0, 0, 0), i) for i in range(50)]
    stream = b"".join(frames)
    whole = P.StreamDecoder().feed(stream)
    for size in (1, 3, 33, 34, 35, 1000):
        d = P.StreamDecoder()
        pieces = [stream[i : i + size] for i in range(0, len(stream), size)]
        assert [x for p in pieces for x in d.feed(p)] == whole
    assert [f.seq for f in whole] == list(range(50))


def test_stream_error_offsets_and_corruption_costs_one_frame():
    frames = [P.encode_frame(P.Ack(i, P.START), i) for i in range(5)]
    bad = bytearray(frames[2])
    bad[3] ^= 0x40
    stream = b"".join(frames[:2]) + bytes(bad) + b"".join(frames[3:])
    out = P.StreamDecoder().feed(stream)
    assert [f.seq for f in out if not isinstance(f, P.ProtocolError)] == [0, 1, 3, 4]
    (err,) = [e for e in out if isinstance(e, P.ProtocolError)]
    assert err.kind == "crc" and err.offset == len(frames[0]) + len(frames[1])


def test_stuck_line_does_not_grow_the_buffer():
    d = P.StreamDecoder()
    out = d.feed(b"\x01" * 10_000)
    assert [e.kind for e in out] == ["too_long"] and d.pending_bytes == 0
    assert d.feed(b"\x01" * 10_000) == []  # still discarding
    good = P.encode_frame(P.Stop(), 9)
    out = d.feed(b"\x00" + good)
    assert len(out) == 1 and out[0].seq == 9


def test_encoder_refuses_what_does_not_fit():
    with pytest.raises(ValueError):
        P.encode_frame(P.ProfileChunk(0, tuple(range(61))), 0)
    with pytest.raises(ValueError):
        P.encode_frame(P.SetGains((1.0,) * 21, (1.0,) * 21, (1.0,) * 21), 0)
    with pytest.raises(ValueError):
        P.encode_frame(P.Telemetry(-1, 0, 0, 0.0, 0, 0, 0, 0, 0, 0, 0), 0)
    with pytest.raises(ValueError):
        P.encode_payload("not a message")


def test_status_range_bits_round_trip():
    for g in P.GYRO_RANGE_CODES_DPS:
        for a in P.ACCEL_RANGE_CODES_G:
            assert P.status_ranges(P.range_bits(g, a) | P.ST_RUNNING) == (g, a)


def _decode_or_error(data: bytes):
    try:
        frame = P.decode_frame(data)
    except P.ProtocolError as e:
        assert e.kind in framing.ERROR_KINDS
        return e
    assert isinstance(frame, P.Frame) and type(frame.message) in P.MESSAGE_IDS
    return frame


# ---- fuzzing: the decoders raise ProtocolError and nothing else ----------------------------

MSG_IDS = sorted(P.MESSAGE_TYPES)


@pytest.mark.slow
@FUZZ
@given(st.binary(max_size=300))
def test_fuzz_decoder(data):
    """10,000 examples, two decoder inputs each: the bytes as a frame, and as a packet behind a valid CRC.

    The second reaches every payload parser with any length and content (a
    random frame almost never passes the CRC); its header is taken from the
    first bytes, biased towards version 1 and the protocol's msg_ids.
    """
    h = data[:4].ljust(4, b"\x00")
    version = 1 if h[0] & 1 else h[0]
    msg_id = MSG_IDS[h[1] % len(MSG_IDS)] if h[2] & 1 else h[1]
    seq = h[3]
    _decode_or_error(data)
    body = bytes([version, msg_id, seq, 0]) + data[4:254]
    packet = body + P.crc16(body).to_bytes(2, "little")
    result = _decode_or_error(P.cobs_encode(packet))
    if isinstance(result, P.Frame):
        # What decodes re-encodes and decodes to the same message (NaN aside: it is unequal to itself).
        again = P.decode_packet(P.encode_packet(result.message, result.seq))
        assert again == result or any(x != x for x in _floats(result.message))


def _floats(msg):
    for v in msg:
        if isinstance(v, float):
            yield v
        elif isinstance(v, tuple):
            yield from (x for x in v if isinstance(x, float))


@pytest.mark.slow
@settings(max_examples=500, deadline=None, database=None)
@given(st.lists(st.binary(max_size=80), max_size=8), st.lists(st.tuples(st.integers(0, 10_000), st.integers(0, 255)), max_size=6))
def test_fuzz_stream_decoder(chunks, flips):
    """Valid frames interleaved with junk and with bytes flipped: never raises, never loses an intact frame."""
    frames = [P.encode_frame(P.Telemetry(i, i, i, 0.5, 0, 0, 0, 0, 0, 0, 0), i) for i in range(4)]
    stream = bytearray(b"".join(c + b"\x00" + f for c, f in zip(chunks, frames * 2)))
    for pos, value in flips:
        if stream:
            stream[pos % len(stream)] = value
    d = P.StreamDecoder()
    out = []
    for i in range(0, len(stream), 17):
        out.extend(d.feed(bytes(stream[i : i + 17])))
    for item in out:
        assert isinstance(item, (P.Frame, P.ProtocolError))
    if not flips:
        assert sum(isinstance(x, P.Frame) for x in out) >= min(len(chunks), 8)
