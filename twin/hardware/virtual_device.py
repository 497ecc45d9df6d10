"""The virtual device: the twin speaking the protocol on a pseudo-terminal, as the rig would over USB.

    device = build_device(DeviceSettings(speed=4, drop_every=500))   # python -m twin.virtual_device is its command
    serve(device)

It opens a pty, prints the path of its serial end (the host opens that path,
or the --link symlink, like any serial port), and then behaves as the
STM32F405 does (firmware/PROTOCOL.md): it answers the commands through
:class:`twin.hardware.device.DeviceCore`, runs the twin's closed loop (MuJoCo plant with
the <dcmotor>, AS5048A encoder, sequence controller, MAX21100 model) in real
time, or --speed times faster, and streams telemetry at the configured rate
while a profile runs.

Faults, on request (command-line flags, or INJECT_FAULT frames at run time):
corrupted bytes (one byte of a frame replaced), dropped frames (their seq
numbers used up, as a lost USB packet would), a disconnect mid-stream (the
port closes after half a frame), clock drift (the device's clock runs fast or
slow against the host's), a time offset (the tick counter jumps), and an
unplug (--unplug-after T --unplug-for N: the USB cable pulled and put back, or
the board's USB re-enumerating: the device closes its pty and removes the
--link symlink, keeps running the profile for N device seconds, its clock and
seq counting on as a real board's would, every frame of the gap lost, then
opens a new pty and points the --link symlink at it, as udev gives a
re-enumerated port the same name; a host follows it through the --link path,
and the device sends again PLUG_GRACE_S after the host has opened it, as a
board's USB CDC stack sends only to a host that has the port open).
--record writes every frame the device produced, with the fault applied to it
("unplugged" for the frames of the gap, "not_open" for those after the
replug and before the host had the port open again), so tests can check the
host against what was really sent.

Files it will not destroy: --link replaces only a symlink to a pty
(/dev/pts/N on Linux, /dev/ttysN on macOS; dangling or not, as an earlier
virtual device leaves it), and refuses, before the device starts, a path
holding anything else (a file, a folder, a link to anything else, a dangling
one included, which may be the user's link to an unmounted disk). --record
refuses an existing file or a symlink (it is opened O_CREAT|O_EXCL|O_NOFOLLOW)
and is written in place, flushed every loop round, so a killed device's record
keeps every frame up to the last round.

The loop runs in 10 ms chunks (one table step): commands take effect at the
next chunk boundary, and the output is written between chunks without
blocking; what the host does not read waits in a bounded queue (frames beyond
it are dropped and flagged ST_TX_OVERFLOW, as the firmware's USB queue would).
While idle with the rotor at rest, MuJoCo is not stepped (nothing moves) and
only the IMU model runs, so a waiting device costs about 2 % of a core.
"""

from __future__ import annotations

import collections
import dataclasses
import math
import os
import select
import signal
import time

import numpy as np

from twin.rig import plant
from twin.sensor import imu_config
from twin.hardware import protocol as P
from twin.rig.controller import CONTROL_RATE_HZ, load_controller
from twin.hardware.device import Action, DeviceCore, check_link_controller
from twin.rig.encoder import load_encoder
from twin.errors import InputError
from twin.hardware.device_faults import FaultPlan, Record
from twin.hardware.pty_port import PtyPort, check_link
from twin.hardware.virtual_rig import TwinLoop

CHUNK_CYCLES = 100  # 10 ms of control cycles per loop iteration: one table step
IDLE_CHUNK_CYCLES = 2000  # idle, the rotor at rest: 200 ms at a time, so a waiting device costs ~1 % CPU
MAX_COAST_CYCLES = 100_000  # 10 s per IMU call at most
MAX_CHUNKS_PER_ROUND = 10  # catch up at most 100 ms before looking at the port again
OUT_QUEUE_LIMIT_BYTES = 1 << 20  # ~30 s of 1 kHz telemetry waiting for a slow host
DRAIN_TIMEOUT_S = 10.0  # how long a disconnect waits for the host to read what was sent
# A replugged port sends once the host has had it open this long: the host's open ends by flushing its input
# (pyserial's reset_input_buffer), and a frame written before that flush would be lost yet recorded as sent.
# pyserial's open takes ~1 ms; 100 ms leaves room for a loaded machine. The frames meanwhile are lost, as a
# board's are until the host opens the port (its CDC stack sends only then).
PLUG_GRACE_S = 0.1
PLUG_POLL_S = 0.005  # how often a replugged device looks whether the host has opened the port yet
class VirtualDevice:
    """The device: DeviceCore answering commands, TwinLoop running, telemetry out, faults in.

    Parameters
    ----------
    core : DeviceCore
        Command handling and settings.
    loop : TwinLoop
        The simulated rig.
    port : PtyPort
        Where the frames go.
    faults : FaultPlan
        Faults to inject.
    record : Record
        The account of every frame produced.
    speed : float
        Device seconds per wall-clock second.
    """

    def __init__(self, core: DeviceCore, loop: TwinLoop, port: PtyPort, faults: FaultPlan, record: Record,
                 speed: float = 1.0, log=None):
        self.core, self.loop, self.port, self.faults, self.record = core, loop, port, faults, record
        self.speed = float(speed)
        self.log = log or (lambda msg: None)
        self._rng = np.random.default_rng(faults.seed)
        self.seq = int(self._rng.integers(P.SEQ_MODULO))  # where the seq starts is arbitrary
        self.frames_produced = 0
        self._rx = b""
        self._commands_received = 0
        self._pending_corrupt = 0
        self._pending_drop = 0
        self._overflow = False
        self.start_cycle = 0  # cycle of tick 0
        self.tick_offset = 0  # added to the tick by a time-offset fault
        self._offset_done = True
        self._final_frame = False
        self._last_imu_index = -1
        self._drift_ppm = faults.clock_drift_ppm
        self._anchor()
        self.alive = True
        self.disconnected = False
        # The unplug fault's state: None (plugged in), "draining" (unplugged: frames produced go nowhere, while
        # the host reads what was sent before), "down" (the pty closed, the link removed), "not_open" (a new pty
        # behind the link, which the host has not opened yet): frames produced in every one but None are lost.
        self.plug: str | None = None
        self._unplug_done = False
        self._replug_cycle = 0  # the cycle at which the link comes back
        self._host_seen_s = None  # time.monotonic() at which the host was seen to open the replugged port
        self.counts = collections.Counter()

    # ---- time ---------------------------------------------------------------------------

    def _anchor(self) -> None:
        # Pacing restarts from now whenever the clock rate changes.
        self._wall0 = time.monotonic()
        self._cycle0 = self.loop.cycle
        self._rate = CONTROL_RATE_HZ * self.speed * (1.0 + self._drift_ppm * 1e-6)

    def due_cycle(self) -> int:
        return self._cycle0 + int((time.monotonic() - self._wall0) * self._rate)

    def cycle_due_s(self, cycle: int) -> float:
        """The time.monotonic() at which the device's clock reaches cycle."""
        return self._wall0 + (cycle - self._cycle0) / self._rate

    def run_time_s(self) -> float:
        """Device seconds since the last START."""
        return (self.loop.cycle - self.start_cycle) / CONTROL_RATE_HZ

    # ---- frames out ---------------------------------------------------------------------------

    def emit(self, msg: tuple, cycle: int | None = None, droppable: bool = False) -> None:
        """Encode, apply faults, queue and record one frame."""
        index = self.frames_produced
        self.frames_produced += 1
        seq = self.seq
        self.seq = (self.seq + 1) % P.SEQ_MODULO
        # A telemetry frame leaves when its cycle is due, as on the rig, however long the chunk took to compute.
        due_s = None if cycle is None else self.cycle_due_s(cycle)
        if self.plug is not None:  # no USB link: the frame is produced (the seq used up) and goes nowhere
            fault = "not_open" if self.plug == "not_open" else "unplugged"
            self.counts[fault] += 1
            self.record.add(index, seq, msg, fault, cycle, due_s)
            return
        if droppable and self.port.queued_bytes > OUT_QUEUE_LIMIT_BYTES:
            self._overflow = True
            self.counts["overflow"] += 1
            self.record.add(index, seq, msg, "overflow", cycle, due_s)
            return
        frame = P.encode_frame(msg, seq)
        fault = self._frame_fault(index)
        if fault == "drop":
            self.counts["drop"] += 1
        else:
            if fault == "corrupt":
                frame = self._corrupt(frame)
                self.counts["corrupt"] += 1
            self.port.send(frame, 0.0 if due_s is None else due_s)
        self.record.add(index, seq, msg, fault, cycle, due_s)

    def _frame_fault(self, index: int) -> str:
        f = self.faults
        if self._pending_drop:
            self._pending_drop -= 1
            return "drop"
        if self._pending_corrupt:
            self._pending_corrupt -= 1
            return "corrupt"
        if (f.drop_every and index % f.drop_every == f.drop_every - 1) or (f.drop_prob and self._rng.random() < f.drop_prob):
            return "drop"
        if (f.corrupt_every and index % f.corrupt_every == f.corrupt_every - 1) or (
                f.corrupt_prob and self._rng.random() < f.corrupt_prob):
            return "corrupt"
        return "none"

    def _corrupt(self, frame: bytes) -> bytes:
        # One byte of the frame's body, never its terminator: a corrupted
        # terminator would also cost the following (intact) frame.
        b = bytearray(frame)
        i = int(self._rng.integers(len(b) - 1))
        b[i] = (b[i] + int(self._rng.integers(1, 256))) % 256
        return bytes(b)

    def telemetry(self, row: list, base_status: int) -> P.Telemetry:
        cycle, enc, mc, step, running, saturated, slip, imu_index = row[:8]
        status = base_status & ~(P.ST_RUNNING | P.ST_SLIP)
        if running:
            status = (status | P.ST_RUNNING) & ~P.ST_DONE  # rows before the end, in the chunk that ends the run
        if saturated:
            status |= P.ST_SATURATED
        if slip:
            status |= P.ST_SLIP
        if imu_index >= 0 and imu_index != self._last_imu_index:
            status |= P.ST_IMU_FRESH
        self._last_imu_index = imu_index
        if self._overflow:
            status |= P.ST_TX_OVERFLOW
            self._overflow = False
        tick = (cycle - self.start_cycle + self.tick_offset) % (1 << 32)
        return P.Telemetry(tick, step, enc, float(np.float32(mc)), *row[8:14], status)

    # ---- frames in ------------------------------------------------------------------------------

    def idle(self) -> bool:
        """Nothing to stream and the rotor at rest: the loop may coast."""
        core = self.core
        return not (core.running or core.stream_idle or self._final_frame) and self.loop.at_rest()

    def coast_to_due(self) -> None:
        """Idle: bring the device's clock up to now in one step (the IMU model runs, MuJoCo rests)."""
        n = (self.due_cycle() - self.loop.cycle) // CHUNK_CYCLES * CHUNK_CYCLES
        while n > 0:  # in pieces: after a long stall (a suspended process) the IMU arrays stay small
            k = min(n, MAX_COAST_CYCLES)
            self.loop.coast(k)
            n -= k

    def read_commands(self) -> None:
        data = self.port.read()
        if not data:
            return
        if self.idle():
            self.coast_to_due()  # a START takes effect now, not where an idle device's clock had got to
        self._rx += data
        *frames, self._rx = self._rx.split(b"\x00")
        if len(self._rx) > P.MAX_ENCODED_BYTES:
            self._rx = b""  # garbage without a terminator: resynchronise on the next 0x00
        for frame in frames:
            if not frame:
                continue
            self._commands_received += 1
            n = self.faults.lose_commands_every
            if n and self._commands_received % n == 0:
                self.counts["lost_command"] += 1
                continue
            reply, action = self.core.handle_frame(frame)
            if reply is not None:
                self.emit(reply)
            if action is not None:
                self.act(action)

    def act(self, action: Action) -> None:
        core, loop = self.core, self.loop
        if action.kind == "start":
            loop.start(core.controller, core.table, loop=bool(action.value))
            self.start_cycle = loop.cycle
            self.tick_offset = 0
            self._offset_done = not self.faults.time_offset_s
            self._last_imu_index = -1
            self.log(f"START ({len(core.table)} points{', looping' if action.value else ''})")
        elif action.kind == "stop":
            if loop.controller is not None:
                self._final_frame = True
                self.log("STOP")
            loop.stop()
        elif action.kind == "imu":
            loop.set_imu(action.value)
        elif action.kind == "fault":
            self.inject(action.value)

    def inject(self, m: P.InjectFault) -> None:
        """A fault requested by INJECT_FAULT."""
        self.counts[f"inject_{m.kind}"] += 1
        if m.kind == P.FAULT_CORRUPT:
            self._pending_corrupt += max(m.count, 1)
        elif m.kind == P.FAULT_DROP:
            self._pending_drop += max(m.count, 1)
        elif m.kind == P.FAULT_DISCONNECT:
            self.faults.disconnect_after_s = self.run_time_s()
        elif m.kind == P.FAULT_CLOCK_DRIFT:
            self._drift_ppm = float(m.value)
            self._anchor()
        elif m.kind == P.FAULT_TIME_OFFSET:
            self.tick_offset += round(m.value * CONTROL_RATE_HZ)

    # ---- the loop ----------------------------------------------------------------------------------

    def step_chunk(self) -> None:
        core = self.core
        streaming = core.running or core.stream_idle or self._final_frame
        rows, finished = self.loop.run_chunk(CHUNK_CYCLES, core.telemetry_decimation, self.start_cycle)
        if finished:
            core.finished()
            self._final_frame = True
            self.log(f"profile finished at {self.run_time_s():.3f} s")
        core.slip = bool(rows and rows[-1][6])
        if streaming:
            base = core.status()
            for row in rows:
                if not (row[4] or core.stream_idle or self._final_frame):
                    break
                self.emit(self.telemetry(row, base), cycle=row[0], droppable=True)
                if not row[4] and self._final_frame:
                    self._final_frame = False  # the one frame that shows the run has ended
        if not self._offset_done and self.run_time_s() >= self.faults.time_offset_at_s:
            self._offset_done = True
            self.tick_offset += round(self.faults.time_offset_s * CONTROL_RATE_HZ)
            self.counts["time_offset"] += 1
            self.log(f"fault: tick counter jumps by {self.faults.time_offset_s:+g} s")

    def disconnect(self) -> None:
        """Let the host read all that was sent, send half a frame, and close the port."""
        self.log(f"fault: disconnecting at {self.run_time_s():.3f} s into the run")
        drained = self.port.drain(DRAIN_TIMEOUT_S)
        row = self.loop.run_chunk(1, 1, self.loop.cycle)[0][0]
        msg = self.telemetry(row, self.core.status())
        frame = P.encode_frame(msg, self.seq)
        index = self.frames_produced
        self.frames_produced += 1
        self.port.send(frame[: len(frame) // 2])
        self.record.add(index, self.seq, msg, "truncated", row[0])
        self.seq = (self.seq + 1) % P.SEQ_MODULO
        self.port.drain(2.0)
        self.record.flush()
        self.port.close()
        self.disconnected = True
        self.alive = False
        if not drained:
            self.log("the host had not read everything before the disconnect")

    def unplug(self) -> None:
        """The USB link drops: from now on the frames produced are lost, and the port closes once the host has read
        what was sent before (or when the link is due back, at the latest).

        Waiting for that read makes the record exact (every frame recorded
        "none" reached the host) without stalling the device's clock: the
        loop runs on meanwhile, as a board's does.
        """
        self._unplug_done = True
        self.plug = "draining"
        self._replug_cycle = self.loop.cycle + round(self.faults.unplug_for_s * CONTROL_RATE_HZ)
        self.counts["unplug"] += 1
        self.log(f"fault: unplugged at {self.run_time_s():.3f} s into the run, for {self.faults.unplug_for_s:g} s")

    def _port_down(self) -> None:
        if not self.port.drained():
            self.log("the host had not read everything sent before the unplug")
        self.record.flush()
        self.port.close()  # the link first, then the pty: the port's name goes with it
        self.plug = "down"

    def replug(self) -> None:
        """The link comes back: a new pty (a re-enumerated port), the --link symlink pointed at it."""
        link = self.port.link
        try:
            self.port = PtyPort(link, wait_for_host=True)
        except InputError as e:  # something else took the link's path meanwhile: keep the pty, without the link
            self.log(f"replug: {e}")
            self.port = PtyPort(None, wait_for_host=True)
        self.plug = "not_open"
        self._host_seen_s = None
        self.log(f"fault: replugged at {self.run_time_s():.3f} s into the run, on {self.port.path}"
                 + (f" (link {self.port.link})" if self.port.link else ""))

    def _check_plug(self) -> None:
        f = self.faults
        if self.plug is None:
            if (f.unplug_after_s is not None and not self._unplug_done and self.core.running
                    and self.run_time_s() >= f.unplug_after_s):
                self.unplug()
            return
        if self.plug == "draining" and (self.loop.cycle >= self._replug_cycle or self.port.drained()):
            self._port_down()
        if self.plug == "down" and self.loop.cycle >= self._replug_cycle:
            self.replug()
        if self.plug == "not_open" and self.port.host_opened():
            now = time.monotonic()
            if self._host_seen_s is None:
                self._host_seen_s = now
            elif now - self._host_seen_s >= PLUG_GRACE_S:
                self.plug = None
                self.log(f"the host opened the replugged port; sending again at {self.run_time_s():.3f} s into the run")

    def run(self, exit_after_s: float | None = None) -> None:
        """Serve until stopped (SIGINT/SIGTERM, a disconnect fault, or exit_after_s of wall time)."""
        wall_end = time.monotonic() + exit_after_s if exit_after_s else None
        while self.alive:
            self._check_plug()
            self.read_commands()
            for _ in range(MAX_CHUNKS_PER_ROUND):
                due = self.due_cycle()
                # A chunk is computed once its first cycle is due; its frames then leave one by one at their
                # cycles' times (PtyPort.send), so their timing does not carry the chunk's compute time.
                if self.loop.cycle > due:
                    break
                if self.idle():
                    self.coast_to_due()
                    break
                self.step_chunk()
                self._check_plug()
                self.port.flush()
                d = self.faults.disconnect_after_s
                if d is not None and self.plug is None and self.core.running and self.run_time_s() >= d:
                    self.disconnect()
                    return
                self.read_commands()
            self.port.flush()
            self.record.flush()
            if wall_end is not None and time.monotonic() >= wall_end:
                break
            next_due = self.cycle_due_s(self.loop.cycle + (IDLE_CHUNK_CYCLES if self.idle() else 0))
            frame_due = self.port.next_due_s()
            if frame_due is not None:
                next_due = min(next_due, frame_due)
            wait_s = max(0.0, min(next_due - time.monotonic(), 0.05 if self.plug is None else PLUG_POLL_S))
            # select, not poll: its timeout has microseconds (poll's whole milliseconds would delay each frame up to 1 ms).
            writable = [self.port.master] if frame_due is not None and frame_due <= time.monotonic() else []
            try:
                # Unplugged, or a new pty not opened yet (its master reports a hang-up): nothing to wait on but the clock.
                fds = [self.port.master] if self.plug in (None, "draining") else []
                select.select(fds, writable if fds else [], [], wait_s)
            except InterruptedError:
                pass

    def close(self) -> None:
        self.record.close()
        self.port.close()


# ---- the device's settings -------------------------------------------------------------------------

@dataclasses.dataclass(frozen=True)
class DeviceSettings:
    """A virtual device's rig, link and faults (python -m twin.virtual_device's options), checked as it is made."""

    axis: str = "pitch"
    seed: int = 0  # of the encoder, IMU and fault draws
    speed: float = 1.0  # device seconds per wall second
    telemetry_rate_hz: int = 1000  # at power-on, dividing 10000
    capacity: int = 16384  # profile table points
    link: str | None = None  # a symlink to the serial end
    record: str | None = None  # a CSV of every frame produced, with its fault
    motor_params: str | None = None
    mount_params: str | None = None
    encoder_params: str | None = None
    controller_params: str | None = None
    imu_params: str | None = None
    gains: str | None = None
    corrupt_every: int = 0
    corrupt_prob: float = 0.0
    drop_every: int = 0
    drop_prob: float = 0.0
    lose_commands_every: int = 0
    disconnect_after: float | None = None  # device seconds after START
    unplug_after: float | None = None
    unplug_for: float = 2.0
    clock_drift_ppm: float = 0.0
    time_offset: float = 0.0
    time_offset_at: float = 1.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.speed) and 0 < self.speed <= 100):
            raise InputError(f"--speed must lie in (0, 100], got {self.speed}")
        if not 1 <= self.telemetry_rate_hz <= CONTROL_RATE_HZ or CONTROL_RATE_HZ % self.telemetry_rate_hz:
            raise InputError(f"--telemetry-rate-hz must divide {CONTROL_RATE_HZ}, got {self.telemetry_rate_hz}")
        if not 2 <= self.capacity <= 65535:
            raise InputError(f"--capacity must lie in 2..65535 points, got {self.capacity}")
        for name in ("corrupt_every", "drop_every", "lose_commands_every"):
            if getattr(self, name) < 0:
                raise InputError(f"--{name.replace('_', '-')} must not be negative")
        for name in ("corrupt_prob", "drop_prob"):
            if not 0 <= getattr(self, name) < 1:
                raise InputError(f"--{name.replace('_', '-')} must lie in [0, 1)")
        if self.disconnect_after is not None and not self.disconnect_after >= 0:
            raise InputError("--disconnect-after must be a non-negative number of seconds")
        if self.unplug_after is not None and not (math.isfinite(self.unplug_after) and self.unplug_after >= 0):
            raise InputError("--unplug-after must be a non-negative number of seconds")
        if not (math.isfinite(self.unplug_for) and 0 < self.unplug_for <= 3600):  # an hour: longer is a rig switched off
            raise InputError(f"--unplug-for must lie in (0, 3600] seconds, got {self.unplug_for}")
        # The files, before anything is loaded or opened (PtyPort and Record check again as they make them).
        if self.link:
            check_link(self.link)
        if self.record and os.path.lexists(self.record):
            raise InputError(f"--record {self.record} exists: a record is a log, give a new file name")
        if not abs(self.clock_drift_ppm) < 1e5:
            raise InputError("--clock-drift-ppm must lie within +-1e5")
        from twin.sea.ship import check_axis

        check_axis(self.axis)


def build_device(a: DeviceSettings, log=None) -> VirtualDevice:
    """A VirtualDevice of these settings (the TOML files loaded, the pty opened)."""
    motor = plant.load_motor(a.motor_params)
    mount = plant.load_mount(a.mount_params)
    controller = load_controller(a.controller_params, a.gains, command_limit=plant.command_limit(motor),
                                 torque_per_command_n_m=plant.torque_per_command(motor))
    check_link_controller(controller, a.controller_params or "controller.toml")  # twin.upload's rule: the same device
    imu_params = imu_config.load_imu(a.imu_params)
    loop = TwinLoop(a.axis, motor, mount, load_encoder(a.encoder_params), imu_params, seed=a.seed)
    core = DeviceCore(controller, imu_params, table_capacity=a.capacity, telemetry_rate_hz=a.telemetry_rate_hz,
                      device_kind=P.DEVICE_VIRTUAL, supports_faults=True,
                      encoder_bits=loop.encoder.params.bits, time_scale=a.speed)
    faults = FaultPlan(a.corrupt_every, a.drop_every, a.corrupt_prob, a.drop_prob, a.lose_commands_every,
                       a.disconnect_after, a.clock_drift_ppm, a.time_offset, a.time_offset_at, a.seed,
                       a.unplug_after, a.unplug_for)
    record = Record(a.record)
    try:
        port = PtyPort(a.link)
    except BaseException:
        record.close()
        if record.path is not None:
            record.path.unlink()  # the header only, made a moment ago by this process: no record of anything
        raise
    return VirtualDevice(core, loop, port, faults, record, speed=a.speed, log=log)


def serve(device: VirtualDevice, exit_after_s: float | None = None) -> None:
    """Serve until SIGTERM, Ctrl-C or exit_after_s wall seconds, then close the device."""
    stop = lambda *_: setattr(device, "alive", False)  # noqa: E731
    signal.signal(signal.SIGTERM, stop)
    signal.signal(signal.SIGINT, stop)
    try:
        device.run(exit_after_s)
    finally:
        device.close()
