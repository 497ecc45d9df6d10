"""The host's end of the serial link: framing on pyserial's reader thread, requests with retry.

The framing is a :class:`serial.threaded.Protocol` (pyserial's pattern, as its
``Packetizer``), independent of the thread that reads the port: the reader
thread hands it whatever bytes arrived, it splits and decodes them with the
pure :class:`twin.hardware.protocol.StreamDecoder` and passes frames on. It does not
reuse ``Packetizer`` itself because that one keeps growing its buffer while
no terminator comes and cannot say where in the stream a bad frame started.

:class:`DeviceClient` sends commands and waits for their reply (ACK, NACK or
INFO, matched by the command's seq), resending the same frame, same seq, when
no reply comes in time; the device answers a repeat without executing it
twice (firmware/PROTOCOL.md). A NACK raises :class:`DeviceRefused` with the
reason in words; a dead port or no reply after every retry raises :class:`LinkError`.

    port = open_port("/dev/ttyACM0")          # or any pyserial URL, loop://, a pty path
    with DeviceClient(port) as dev:
        print(dev.info())
        dev.upload_profile(table_rad)
        dev.start()
"""

from __future__ import annotations

import os
import threading
import time
from collections.abc import Callable, Sequence

import serial
import serial.threaded

from twin.hardware import protocol as P
from twin.errors import InputError

DEFAULT_TIMEOUT_S = 0.5  # a reply takes ~1 ms over USB; the virtual device answers within a 10 ms chunk
DEFAULT_RETRIES = 5


class LinkError(Exception):
    """The link failed: the port closed, or a command got no reply after every retry."""


class DeviceRefused(LinkError):
    """The device answered NACK.

    Attributes
    ----------
    request : NamedTuple
        The command refused.
    nack : protocol.Nack
        The device's answer (reason, detail).
    """

    def __init__(self, request, nack: P.Nack):
        super().__init__(f"the device refused {type(request).__name__}: {nack.describe()}")
        self.request = request
        self.nack = nack


def open_port(url: str, timeout_s: float | None = None) -> serial.SerialBase:
    """Open a device path or a pyserial URL (loop://, socket://, spy://...) for the link.

    The baud rate is irrelevant for USB CDC and a pty; 115200 is set for real UARTs.

    Raises
    ------
    InputError
        The port does not exist or cannot be opened (one line naming it).
    """
    try:
        port = serial.serial_for_url(url, baudrate=115200, timeout=timeout_s, do_not_open=True)
        if hasattr(port, "exclusive") and not url.startswith(("loop://", "socket://", "spy://")):
            port.exclusive = True  # two programs reading one port would steal each other's frames
        port.open()
        return port
    except (serial.SerialException, OSError, ValueError) as e:
        raise InputError(f"cannot open port {url}: {e}") from None


class ReaderThread(serial.threaded.ReaderThread):
    """pyserial's reader thread, ending through connection_lost on any port failure.

    pyserial's own loop catches SerialException from read() but not the
    OSError that ``in_waiting`` raises when a pty's other end has closed (EIO):
    its thread would die without telling the protocol, and a capture would
    wait for a device that is gone. This loop is pyserial's with that case added.
    """

    def run(self) -> None:
        if not hasattr(self.serial, "cancel_read"):
            self.serial.timeout = 1
        self.protocol = self.protocol_factory()
        try:
            self.protocol.connection_made(self)
        except Exception as e:  # noqa: BLE001 - handed to the protocol, as pyserial does
            self.alive = False
            self.protocol.connection_lost(e)
            self._connection_made.set()
            return
        error = None
        self._connection_made.set()
        while self.alive and self.serial.is_open:
            try:
                data = self.serial.read(self.serial.in_waiting or 1)
            except (serial.SerialException, OSError, TypeError) as e:  # TypeError: fd closed under us
                error = e
                break
            if data:
                try:
                    self.protocol.data_received(data)
                except Exception as e:  # noqa: BLE001 - the protocol's failure ends the link, as in pyserial
                    error = e
                    break
        self.alive = False
        self.protocol.connection_lost(error)
        self.protocol = None


class LinkProtocol(serial.threaded.Protocol):
    """Frames from the bytes the reader thread receives; replies matched to waiting requests.

    Parameters
    ----------
    on_raw : callable(data: bytes, host_time_ns: int), optional
        Every chunk of bytes as it arrived, before decoding (capture writes it to disk).
    on_frame : callable(frame: Frame, host_time_ns: int), optional
        Every decoded frame.
    on_error : callable(error: ProtocolError, host_time_ns: int), optional
        Every frame that failed to decode.
    """

    def __init__(self, on_raw: Callable | None = None, on_frame: Callable | None = None, on_error: Callable | None = None):
        self.decoder = P.StreamDecoder()
        self.on_raw, self.on_frame, self.on_error = on_raw, on_frame, on_error
        self.transport = None
        self.lost = threading.Event()
        self.lost_reason: BaseException | None = None
        self.last_rx_monotonic = time.monotonic()
        # A valid frame's arrival, and the bytes and undecodable frames since: a port that streams noise is silent too.
        self.last_frame_monotonic = self.last_rx_monotonic
        self.bytes_since_frame = 0
        self.errors_since_frame = 0
        self._waiters: dict[tuple[int, int], list] = {}
        self._lock = threading.Lock()

    def connection_made(self, transport) -> None:
        self.transport = transport

    def data_received(self, data: bytes) -> None:
        t_ns = time.time_ns()
        self.last_rx_monotonic = time.monotonic()
        self.bytes_since_frame += len(data)
        if self.on_raw is not None:
            self.on_raw(data, t_ns)
        for item in self.decoder.feed(data):
            if isinstance(item, P.ProtocolError):
                self.errors_since_frame += 1
                if self.on_error is not None:
                    self.on_error(item, t_ns)
                continue
            self.last_frame_monotonic = self.last_rx_monotonic
            self.bytes_since_frame = self.errors_since_frame = 0
            msg = item.message
            if type(msg) in (P.Ack, P.Nack, P.Info):
                self._resolve(msg)
            if self.on_frame is not None:
                self.on_frame(item, t_ns)

    def connection_lost(self, exc) -> None:
        # pyserial's default re-raises exc in the reader thread; record it instead.
        self.transport = None
        self.lost_reason = exc
        self.lost.set()
        with self._lock:
            for waiter in self._waiters.values():
                waiter[0].set()

    # ---- request/reply matching -------------------------------------------------------

    def expect(self, seq: int, msg_id: int) -> list:
        """Register interest in the reply to (seq, msg_id): [event, reply]."""
        waiter = [threading.Event(), None]
        with self._lock:
            self._waiters[(seq, msg_id)] = waiter
        return waiter

    def forget(self, seq: int, msg_id: int) -> None:
        with self._lock:
            self._waiters.pop((seq, msg_id), None)

    def _resolve(self, msg) -> None:
        msg_id = P.GET_INFO if type(msg) is P.Info else msg.acked_msg_id
        with self._lock:
            waiter = self._waiters.get((msg.acked_seq, msg_id))
        if waiter is not None and waiter[1] is None:
            waiter[1] = msg
            waiter[0].set()


class DeviceClient:
    """Commands to the device over an open port, each acknowledged, with retry.

    Parameters
    ----------
    port : serial.SerialBase
        From :func:`open_port`; closed by :meth:`close`.
    on_raw, on_frame, on_error : callable, optional
        As for :class:`LinkProtocol` (capture records and decodes telemetry through them).
    timeout_s : float
        How long to wait for each reply before resending.
    retries : int
        Resends after the first try.
    seq : int, optional
        First seq to use; random by default, so that a new host session does
        not repeat the last seq of the previous one (the device would take it
        for a retry).

    Attributes
    ----------
    retries_used : int
        Resends so far (each a frame or its reply lost).
    """

    def __init__(self, port, on_raw=None, on_frame=None, on_error=None, timeout_s: float = DEFAULT_TIMEOUT_S,
                 retries: int = DEFAULT_RETRIES, seq: int | None = None):
        self.port = port
        self.protocol = LinkProtocol(on_raw, on_frame, on_error)
        self.timeout_s = timeout_s
        self.retries = retries
        self.retries_used = 0
        self.on_sent: Callable[[bytes, int], None] | None = None  # capture logs what it sends too
        self._seq = int.from_bytes(os.urandom(2), "little") if seq is None else seq % P.SEQ_MODULO
        self._seq_lock = threading.Lock()
        self._thread = ReaderThread(port, lambda: self.protocol)
        self._thread.start()
        self._thread.connect()

    def __enter__(self) -> DeviceClient:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    @property
    def connected(self) -> bool:
        return not self.protocol.lost.is_set()

    def next_seq(self) -> int:
        with self._seq_lock:
            seq = self._seq
            self._seq = (self._seq + 1) % P.SEQ_MODULO
        return seq

    def send(self, message, seq: int | None = None) -> int:
        """Write one frame without waiting; returns its seq."""
        seq = self.next_seq() if seq is None else seq
        frame = P.encode_frame(message, seq)
        if self.on_sent is not None:
            self.on_sent(frame, time.time_ns())
        try:
            self._thread.write(frame)
        except (serial.SerialException, OSError, AttributeError) as e:
            raise LinkError(f"cannot write to the port: {e}") from None
        return seq

    def request(self, message, timeout_s: float | None = None, retries: int | None = None, seq: int | None = None):
        """Send a command and return its reply (Ack or Info), resending on silence.

        Raises
        ------
        DeviceRefused
            The device answered NACK.
        LinkError
            The port closed, or no reply after 1 + retries tries.
        """
        timeout_s = self.timeout_s if timeout_s is None else timeout_s
        retries = self.retries if retries is None else retries
        seq = self.next_seq() if seq is None else seq
        msg_id = P.MESSAGE_IDS[type(message)]
        waiter = self.protocol.expect(seq, msg_id)
        try:
            for attempt in range(1 + retries):
                if self.protocol.lost.is_set():
                    break
                if attempt:
                    self.retries_used += 1
                self.send(message, seq)
                waiter[0].wait(timeout_s)
                reply = waiter[1]
                if reply is not None:
                    if type(reply) is P.Nack:
                        raise DeviceRefused(message, reply)
                    return reply
        finally:
            self.protocol.forget(seq, msg_id)
        if self.protocol.lost.is_set():
            raise LinkError(f"the port closed while waiting for the reply to {type(message).__name__}"
                            f" ({self.protocol.lost_reason or 'closed'})")
        raise LinkError(f"no reply to {type(message).__name__} after {1 + retries} tries of {timeout_s:g} s")

    # ---- commands ---------------------------------------------------------------------------

    def info(self) -> P.Info:
        """The device's INFO; refuses a device speaking another protocol version."""
        info = self.request(P.GetInfo())
        if info.protocol_version != P.PROTOCOL_VERSION:
            raise LinkError(f"the device speaks protocol version {info.protocol_version}, this host {P.PROTOCOL_VERSION}")
        return info

    def start(self, loop: bool = False, seq: int | None = None) -> P.Ack:
        return self.request(P.Start(loop), seq=seq)

    def stop(self) -> P.Ack:
        return self.request(P.Stop())

    def upload_profile(self, table_rad: Sequence[float], progress: Callable[[int, int], None] | None = None,
                       step_period_us: int = 10000) -> int:
        """PROFILE_BEGIN, the chunks in order, PROFILE_END with the checksum; returns the CRC.

        The values travel as float32; the checksum is over those float32 bytes,
        so the device refuses a table that arrived altered.
        """
        values = [float(v) for v in table_rad]
        n = len(values)
        self.request(P.ProfileBegin(n, step_period_us))
        for offset in range(0, n, P.MAX_PROFILE_CHUNK_POINTS):
            chunk = tuple(values[offset : offset + P.MAX_PROFILE_CHUNK_POINTS])
            self.request(P.ProfileChunk(offset, chunk))
            if progress is not None:
                progress(offset + len(chunk), n)
        crc = P.table_crc(values)
        self.request(P.ProfileEnd(n, crc))
        return crc

    def set_gains(self, speeds_rad_s, kp_per_rad, ki_per_rad_s) -> P.Ack:
        return self.request(P.SetGains(tuple(speeds_rad_s), tuple(kp_per_rad), tuple(ki_per_rad_s)))

    def set_thresholds(self, error_threshold_rad, velocity_threshold_rad_s, mu1, mu2, command_limit) -> P.Ack:
        return self.request(P.SetThresholds(error_threshold_rad, velocity_threshold_rad_s, mu1, mu2, command_limit))

    def set_imu(self, gyro_range_dps, accel_range_g, odr_hz, gyro_bandwidth_hz, accel_bandwidth_divisor) -> P.Ack:
        return self.request(P.SetImu(gyro_range_dps, accel_range_g, odr_hz, gyro_bandwidth_hz, accel_bandwidth_divisor))

    def set_telemetry(self, rate_hz: int, stream_idle: bool = False) -> P.Ack:
        return self.request(P.SetTelemetry(rate_hz, stream_idle))

    def inject_fault(self, kind: int, count: int = 1, value: float = 0.0) -> P.Ack:
        return self.request(P.InjectFault(kind, count, value))

    def close(self) -> None:
        """Stop the reader thread and close the port."""
        try:
            self._thread.close()
        except (serial.SerialException, OSError):
            pass
