"""The host side of the link: framing on pyserial's reader thread, requests, retries and refusals.

A DeviceCore behind a real pseudo-terminal plays the device (no simulation),
so these tests exercise a real serial port without the twin's loop.
"""

import os
import select
import threading
import time
import tty

import pytest
import serial
import serial.threaded

from twin.rig import plant
from twin.sensor import imu_config
from twin.hardware import link
from twin.hardware import framing
from twin.hardware import protocol as P
from twin.rig.controller import load_controller
from twin.hardware.device import DeviceCore
from twin.errors import InputError


def test_protocol_frames_on_loop_url():
    """LinkProtocol on loop:// (pyserial's own test transport): frames and errors, in any pieces."""
    port = serial.serial_for_url("loop://", timeout=0.05)
    frames, errors = [], []
    proto = link.LinkProtocol(on_frame=lambda f, t: frames.append(f), on_error=lambda e, t: errors.append(e))
    with serial.threaded.ReaderThread(port, lambda: proto):
        wire = b"".join(P.encode_frame(P.Telemetry(i, 0, i, 0.0, 0, 0, 0, 0, 0, 0, 0), i) for i in range(200))
        bad = bytearray(P.encode_frame(P.Stop(), 7))
        bad[2] ^= 0xFF
        for i in range(0, len(wire), 97):
            port.write(wire[i : i + 97])
        port.write(bytes(bad) + P.encode_frame(P.Stop(), 8))
        deadline = time.monotonic() + 10
        while len(frames) < 201 and time.monotonic() < deadline:
            time.sleep(0.01)
    assert [f.seq for f in frames] == list(range(200)) + [8]
    assert len(errors) == 1 and errors[0].kind in framing.ERROR_KINDS


class PtyDevice:
    """A DeviceCore answering on the master side of a pty, in a thread.

    lose_every: ignore every N-th command (lost on the way in);
    drop_reply_every: do not send every N-th reply (lost on the way out).
    """

    def __init__(self, lose_every=0, drop_reply_every=0, silent=False):
        controller = load_controller(command_limit=plant.command_limit(plant.load_motor()))
        self.core = DeviceCore(controller, imu_config.load_imu(), table_capacity=300)
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)
        self.path = os.ttyname(self.slave)
        self.lose_every, self.drop_reply_every, self.silent = lose_every, drop_reply_every, silent
        self.received = self.replies = 0
        self.seq = 1000
        self.alive = True
        self.thread = threading.Thread(target=self._serve, daemon=True)
        self.thread.start()

    def _serve(self):
        buf = b""
        while self.alive:
            r, _, _ = select.select([self.master], [], [], 0.02)
            if not r:
                continue
            try:
                buf += os.read(self.master, 4096)
            except OSError:
                return
            *frames, buf = buf.split(b"\x00")
            for frame in frames:
                if not frame:
                    continue
                self.received += 1
                if self.silent or (self.lose_every and self.received % self.lose_every == 0):
                    continue
                reply, _ = self.core.handle_frame(frame)
                self.replies += 1
                if reply is None or (self.drop_reply_every and self.replies % self.drop_reply_every == 0):
                    self.seq += 1  # a lost frame still uses its seq
                    continue
                os.write(self.master, P.encode_frame(reply, self.seq))
                self.seq += 1

    def close(self):
        self.alive = False
        self.thread.join(2)
        for fd in (self.master, self.slave):
            try:
                os.close(fd)
            except OSError:
                pass


@pytest.fixture
def device():
    d = PtyDevice()
    yield d
    d.close()


def test_requests_over_a_pty(device):
    with link.DeviceClient(link.open_port(device.path), timeout_s=1.0) as dev:
        info = dev.info()
        assert info.protocol_version == 1 and info.table_capacity == 300
        table = [0.001 * i for i in range(250)]
        crc = dev.upload_profile(table)
        assert crc == P.table_crc(table) and dev.retries_used == 0
        assert dev.info().table_points == 250
        assert type(dev.start()) is P.Ack
        with pytest.raises(link.DeviceRefused) as e:
            dev.request(P.ProfileBegin(10))
        assert e.value.nack.reason == P.BUSY and "stop it first" in str(e.value)
        dev.stop()
        with pytest.raises(link.DeviceRefused) as e:
            dev.upload_profile([0.0] * 301)
        assert e.value.nack.reason == P.TOO_LONG and e.value.nack.detail == 300


def test_retries_recover_lost_commands_and_replies():
    d = PtyDevice(lose_every=3, drop_reply_every=4)
    try:
        with link.DeviceClient(link.open_port(d.path), timeout_s=0.1, retries=5) as dev:
            table = [0.002 * i for i in range(240)]
            dev.upload_profile(table)
            dev.set_gains((0.1, 1.0, 10.0), (10.0, 11.0, 12.0), (80.0, 90.0, 100.0))
            assert dev.retries_used > 0
        # Each command was executed once: a repeat is answered from the stored reply.
        assert d.core.table == pytest.approx(table, abs=1e-6) and d.core.repeats_answered > 0
        assert d.core.controller.kp_per_rad == (10.0, 11.0, 12.0)
    finally:
        d.close()


def test_no_reply_and_closed_port_raise_link_error():
    d = PtyDevice(silent=True)
    try:
        with link.DeviceClient(link.open_port(d.path), timeout_s=0.05, retries=2) as dev:
            t0 = time.monotonic()
            with pytest.raises(link.LinkError, match="no reply to GetInfo after 3 tries"):
                dev.info()
            assert time.monotonic() - t0 < 2.0 and dev.retries_used == 2
            d.close()  # the device end goes away
            with pytest.raises(link.LinkError):
                for _ in range(20):
                    dev.info()
            assert dev.protocol.lost.wait(5.0)  # the reader thread sees the hang-up on its own
            assert not dev.connected
            with pytest.raises(link.LinkError, match="closed"):
                dev.info()
    finally:
        d.close()


def test_open_port_refuses_a_missing_device():
    with pytest.raises(InputError, match="cannot open port /nonexistent/tty"):
        link.open_port("/nonexistent/tty")
