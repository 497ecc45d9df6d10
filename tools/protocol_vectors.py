"""Write tests/vectors/protocol_vectors.json: message fields -> exact frame bytes, for Python and C.

    python tools/protocol_vectors.py            # (re)write the file
    python tools/protocol_vectors.py --check    # exit 1 if the file differs from what the code gives

The vectors come from twin/hardware/protocol.py; tests/test_protocol.py checks the file
is current and checks the encoder against hand-built bytes, so a change to the
protocol shows up as a diff of this file that the C side must follow.
Every float is exactly representable in float32 (the wire type), so the JSON
double is the float32 value with no rounding on either side.
"""

from __future__ import annotations

import argparse
import json
import struct
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from twin.hardware import protocol as P  # noqa: E402

OUT = Path(__file__).resolve().parent.parent / "tests" / "vectors" / "protocol_vectors.json"


def f32(x: float) -> float:
    """x rounded to float32, as a Python float (exact in JSON)."""
    return struct.unpack("<f", struct.pack("<f", x))[0]


def messages() -> list[tuple[str, int, object]]:
    """(name, seq, message) of every vector."""
    chunk60 = tuple(f32(0.001 * i - 0.03) for i in range(60))
    gains_speeds = tuple(f32(0.05 * 1.35 ** i) for i in range(20))
    return [
        ("get_info", 0, P.GetInfo()),
        ("start", 1, P.Start(loop=False)),
        ("start_loop", 2, P.Start(loop=True)),
        ("stop", 0xFFFF, P.Stop()),
        ("profile_begin", 3, P.ProfileBegin(2001, 10000)),
        ("profile_chunk_3", 4, P.ProfileChunk(0, (0.0, 0.25, -0.5))),
        ("profile_chunk_60", 5, P.ProfileChunk(1980, chunk60)),
        ("profile_end", 6, P.ProfileEnd(3, P.table_crc((0.0, 0.25, -0.5)))),
        ("set_gains_2", 7, P.SetGains((f32(0.05), 15.0), (9.5, 20.5), (85.25, 335.5))),
        ("set_gains_20", 8, P.SetGains(gains_speeds, tuple(f32(10.0 + 0.5 * i) for i in range(20)),
                                       tuple(f32(85.0 + 12.5 * i) for i in range(20)))),
        ("set_thresholds", 9, P.SetThresholds(f32(0.001), 0.5, 1.0, 1.0, f32(2.392))),
        ("set_imu", 10, P.SetImu(250, 2, 1000.0, 100.0, 48)),
        ("set_telemetry", 11, P.SetTelemetry(1000, False)),
        ("set_telemetry_idle", 12, P.SetTelemetry(500, True)),
        ("inject_fault", 13, P.InjectFault(P.FAULT_TIME_OFFSET, 1, 0.5)),
        ("ack", 0x1234, P.Ack(3, P.PROFILE_BEGIN)),
        ("nack", 0x1235, P.Nack(5, P.PROFILE_CHUNK, P.OUT_OF_ORDER, 60)),
        ("telemetry", 0xFFFF, P.Telemetry(123456, 17, 8191, -0.5, 1, -2, 300, -32768, 32767, 16384,
                                          P.ST_RUNNING | P.ST_PROFILE_LOADED | P.ST_IMU_FRESH)),
        ("telemetry_zeros", 0, P.Telemetry(0, 0, 0, 0.0, 0, 0, 0, 0, 0, 0, 0)),
        ("telemetry_idle", 0x0100, P.Telemetry(4294967295, 0xFFFF, 16383, f32(2.392), -1, -1, -1, -1, -1, -1,
                                               P.ST_DONE | P.ST_PROFILE_LOADED | (3 << P.ST_GYRO_RANGE_SHIFT)
                                               | (1 << P.ST_ACCEL_RANGE_SHIFT))),
        ("info", 0x00FF, P.Info(0, 1, P.DEVICE_HARDWARE, 0, 1, 0, 14, 10000, 1000, 0, 16384, 2001,
                                P.ST_PROFILE_LOADED, 250, 2, 1000.0, 100.0, 48, 1.0)),
    ]


def fields(msg) -> dict:
    return {k: (list(v) if isinstance(v, tuple) else v) for k, v in msg._asdict().items()}


def invalid_frames() -> list[dict]:
    """Frames the decoder must refuse, with the ProtocolError kind (C: the PROTO_ERR_* code)."""
    good = P.encode_packet(P.Telemetry(1, 2, 3, 0.5, 4, 5, 6, 7, 8, 9, 0), 42)

    def with_crc(body: bytes) -> bytes:
        return P.cobs_encode(body + struct.pack("<H", P.crc16(body)))

    flipped = bytearray(good)
    flipped[10] ^= 0x01
    out = [
        ("bad_crc", P.cobs_encode(bytes(flipped)), "crc"),
        ("crc_big_endian", P.cobs_encode(good[:-2] + good[-2:][::-1]), "crc"),
        ("version_2", with_crc(bytes([2]) + good[1:-2]), "version"),
        ("unknown_message", with_crc(bytes([1, 0x42, 0, 0])), "unknown_message"),
        ("telemetry_25_bytes", with_crc(good[:-3]), "length"),
        ("stop_with_payload", with_crc(bytes([1, P.STOP, 0, 0, 0])), "length"),
        ("chunk_count_0", with_crc(bytes([1, P.PROFILE_CHUNK, 0, 0, 0, 0, 0])), "length"),
        ("chunk_count_mismatch", with_crc(bytes([1, P.PROFILE_CHUNK, 0, 0, 0, 0, 2]) + struct.pack("<f", 1.0)), "length"),
        ("gains_count_mismatch", with_crc(bytes([1, P.SET_GAINS, 0, 0, 3]) + bytes(12 * 2)), "length"),
        ("packet_over_254_bytes", with_crc(bytes([1, P.SET_GAINS, 0, 0, 21]) + bytes(12 * 21)), "too_long"),
        ("too_short", P.cobs_encode(bytes([1, P.STOP, 0, 0, 0])), "too_short"),
        ("cobs_overrun", bytes([0x05, 0x01, 0x02]), "cobs"),
        ("too_long", bytes([0xFF] * 256), "too_long"),
    ]
    return [{"name": n, "frame_hex": f.hex(), "error": e} for n, f, e in out]


def build() -> dict:
    cobs_cases = [b"", b"\x00", b"\x00\x00", b"\x11\x22\x00\x33", b"\x11\x22\x33\x44", b"\x11\x00\x00\x00",
                  bytes(range(1, 255)), bytes(range(0, 255)), bytes(range(1, 256)), bytes(range(2, 256)) + b"\x00"]
    stream_frames = [P.encode_frame(P.Ack(1, P.START), 100), P.encode_frame(P.Telemetry(10, 0, 5, 0.0, 0, 0, 0, 0, 0, 0, 1), 101)]
    noisy = b"\x13\x37\x00" + stream_frames[0] + b"\x00" + bytes([0x05, 0x01, 0x00]) + stream_frames[1]
    return {
        "description": "twin serial protocol test vectors (firmware/PROTOCOL.md); generated by tools/protocol_vectors.py",
        "protocol_version": P.PROTOCOL_VERSION,
        "crc16_ccitt_false": [{"data_hex": d.hex(), "crc": P.crc16(d)} for d in (b"123456789", b"", b"\x00", b"\xff" * 4)],
        "cobs": [{"raw_hex": c.hex(), "encoded_hex": P.cobs_encode(c).hex()} for c in cobs_cases],
        "table_crc": [{"angles_rad": [0.0, 0.25, -0.5], "crc": P.table_crc((0.0, 0.25, -0.5))}],
        "frames": [{"name": name, "message": type(m).__name__, "msg_id": P.MESSAGE_IDS[type(m)], "seq": seq,
                    "fields": fields(m), "packet_hex": P.encode_packet(m, seq).hex(),
                    "frame_hex": P.encode_frame(m, seq).hex()} for name, seq, m in messages()],
        "invalid_frames": invalid_frames(),
        "stream": {
            "bytes_hex": noisy.hex(),
            "expect": ["error:cobs", "frame:ack", "error:cobs", "frame:telemetry"],
            "note": "garbage before the first frame, an empty frame (skipped), a broken frame, then a good one",
        },
    }


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="tools/protocol_vectors.py", description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="compare with the file instead of writing it")
    a = parser.parse_args(argv)
    text = json.dumps(build(), indent=1) + "\n"
    if a.check:
        same = OUT.exists() and OUT.read_text() == text
        print(f"{OUT}: {'current' if same else 'OUT OF DATE: run python tools/protocol_vectors.py'}")
        return 0 if same else 1
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(text)
    print(f"wrote {OUT} ({len(build()['frames'])} frames, {len(invalid_frames())} invalid frames)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
