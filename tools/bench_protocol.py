"""Benchmark: frames per second through the protocol's decoder and encoder, and through a real pty.

    python tools/bench_protocol.py [--frames 200000] [--repeat 3]

Prints each figure (best of --repeat). Not a test: the machine is shared, so
read the figures against the 1 kHz telemetry they must carry (the target is
50,000 frames/s for the decoder).

- stream decoder: StreamDecoder.feed on telemetry frames in 4 KiB pieces
  (split, COBS, CRC, payload), the path capture and conversion use;
- decode_frame: one frame at a time;
- encoder: encode_frame of a telemetry message;
- pty: frames written into a pseudo-terminal and decoded by the host's
  LinkProtocol on pyserial's reader thread, end to end.
"""

from __future__ import annotations

import argparse
import os
import sys
import threading
import time
import tty
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from twin.hardware import protocol as P  # noqa: E402


def telemetry_frames(n: int) -> list[bytes]:
    """Realistic frames: counts and commands that vary (zeros and non-zeros as in a run)."""
    return [P.encode_frame(P.Telemetry(10 * i, i // 100, (i * 7) % 16384, 0.001 * (i % 2000) - 1.0,
                                       i % 300 - 150, -(i % 50), 3, 100 - i % 200, 16384 - i % 30, i % 5, 0x0013),
                           i) for i in range(n)]


def best(fn, repeat: int) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def bench_pty(stream: bytes, n: int) -> float:
    """Seconds to push the stream through a pty into LinkProtocol on pyserial's reader thread."""
    from twin.hardware.link import LinkProtocol, ReaderThread
    import serial

    master, slave = os.openpty()
    tty.setraw(slave)
    port = serial.Serial(os.ttyname(slave), timeout=None)
    done = threading.Event()
    count = [0]

    def on_frame(frame, t_ns):
        count[0] += 1
        if count[0] == n:
            done.set()

    thread = ReaderThread(port, lambda: LinkProtocol(on_frame=on_frame))
    thread.start()
    thread.connect()
    t0 = time.perf_counter()
    view = memoryview(stream)
    while view:
        k = os.write(master, view[:65536])
        view = view[k:]
    done.wait(120)
    dt = time.perf_counter() - t0
    thread.close()
    os.close(master)
    os.close(slave)
    if count[0] != n:
        raise RuntimeError(f"pty: {count[0]} of {n} frames arrived")
    return dt


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="tools/bench_protocol.py", description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=200_000, help="frames per measurement (default 200000)")
    parser.add_argument("--repeat", type=int, default=3, help="measurements, best taken (default 3)")
    a = parser.parse_args(argv)
    n = a.frames
    frames = telemetry_frames(n)
    stream = b"".join(frames)
    pieces = [stream[i : i + 4096] for i in range(0, len(stream), 4096)]
    bodies = [f[:-1] for f in frames]
    msg = P.Telemetry(123456, 17, 8191, -0.5, 1, -2, 300, -32768, 32767, 16384, 0x13)

    def stream_decode():
        d = P.StreamDecoder()
        got = sum(len(d.feed(p)) for p in pieces)
        assert got == n and d.errors == 0

    def frame_decode():
        for b in bodies:
            P.decode_frame(b)

    def encode():
        for i in range(n):
            P.encode_frame(msg, i)

    print(f"{n} telemetry frames of {len(stream) / n:.1f} bytes on average; best of {a.repeat}")
    for name, fn in (("stream decoder (StreamDecoder.feed, 4 KiB pieces)", stream_decode),
                     ("decode_frame, one frame at a time", frame_decode),
                     ("encoder (encode_frame)", encode)):
        dt = best(fn, a.repeat)
        print(f"  {name:52s} {n / dt:10,.0f} frames/s  ({dt / n * 1e6:.2f} us per frame)")
    dt = best(lambda: bench_pty(stream, n), 1)
    print(f"  {'pty -> pyserial ReaderThread -> LinkProtocol':52s} {n / dt:10,.0f} frames/s  "
          f"({len(stream) / dt / 1e6:.1f} MB/s)")
    print("  1 kHz telemetry needs 1,000 frames/s; the 10 kHz maximum 10,000; the target is 50,000")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
