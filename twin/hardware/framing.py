"""The byte-level framing of the serial protocol: COBS (a frame is COBS(packet) 0x00) and the packet's CRC-16/CCITT-FALSE (firmware/PROTOCOL.md)."""

from __future__ import annotations

import binascii

CRC_INIT = 0xFFFF  # CRC-16/CCITT-FALSE: poly 0x1021, init 0xFFFF, no reflection, no final xor
ERROR_KINDS = ("cobs", "too_short", "too_long", "crc", "version", "unknown_message", "length")


class ProtocolError(ValueError):
    """A frame that cannot be decoded: the only exception the decoders raise.

    Parameters
    ----------
    kind : str
        One of ERROR_KINDS: 'cobs' (invalid COBS), 'too_short' (packet under 6
        bytes), 'too_long' (frame over 255 encoded bytes), 'crc' (checksum
        mismatch), 'version' (unsupported version byte), 'unknown_message'
        (msg_id not in the protocol), 'length' (payload size wrong for the msg_id).
    detail : str
        What was found, for a log line.
    offset : int or None
        Byte offset of the frame's first byte in the stream (StreamDecoder only).
    """

    def __init__(self, kind: str, detail: str = "", offset: int | None = None):
        super().__init__(f"{kind}: {detail}" if detail else kind)
        self.kind = kind
        self.detail = detail
        self.offset = offset


# ---- COBS and CRC ---------------------------------------------------------------------------

def crc16(data: bytes) -> int:
    """CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection, xorout 0); '123456789' -> 0x29B1."""
    return binascii.crc_hqx(data, CRC_INIT)


def cobs_encode(data: bytes) -> bytes:
    """Consistent Overhead Byte Stuffing (Cheshire and Baker, 1999): no 0x00 in the output.

    Canonical form: a final block of exactly 254 non-zero bytes ends the
    output (no trailing 0x01 block), as in the usual reference code.
    """
    out = bytearray()
    segments = bytes(data).split(b"\x00")
    last = len(segments) - 1
    for i, seg in enumerate(segments):
        while len(seg) >= 254:
            out.append(0xFF)
            out += seg[:254]
            seg = seg[254:]
            if not seg and i == last:
                return bytes(out)
        out.append(len(seg) + 1)
        out += seg
    return bytes(out)


def cobs_decode(data: bytes) -> bytes:
    """Inverse of cobs_encode (also accepts a trailing 0x01 after a 254-byte block).

    Raises
    ------
    ProtocolError
        kind 'cobs': a 0x00 byte, a block running past the end, or empty input.
    """
    n = len(data)
    if n == 0:
        raise ProtocolError("cobs", "empty frame")
    if data[0] == n:  # fast path: one block, no 0x00 in the packet
        if data.find(0) >= 0:
            raise ProtocolError("cobs", "0x00 inside a frame")
        return bytes(data[1:])
    out = bytearray()
    i = 0
    while i < n:
        code = data[i]
        if code == 0:
            raise ProtocolError("cobs", f"0x00 code byte at {i}")
        j = i + code
        if j > n:
            raise ProtocolError("cobs", f"block at {i} runs {j - n} bytes past the end")
        block = data[i + 1 : j]
        if block.find(0) >= 0:
            raise ProtocolError("cobs", "0x00 inside a frame")
        out += block
        if code != 0xFF and j < n:
            out.append(0)
        i = j
    return bytes(out)
