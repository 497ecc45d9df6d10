"""The device's command state machine (twin.hardware.device.DeviceCore), frame in, reply out."""

import pytest

from twin.rig import plant
from twin.sensor import imu_config
from twin.hardware import protocol as P
from twin.rig.controller import load_controller
from twin.hardware.device import DeviceCore


@pytest.fixture
def core():
    controller = load_controller(command_limit=plant.command_limit(plant.load_motor()))
    return DeviceCore(controller, imu_config.load_imu(), table_capacity=100)


class Host:
    """Numbers the commands as a host does and feeds them to the core as wire frames."""

    def __init__(self, core):
        self.core = core
        self.seq = 500

    def send(self, msg, seq=None):
        if seq is None:
            seq, self.seq = self.seq, self.seq + 1
        frame = P.encode_frame(msg, seq)[:-1]
        return self.core.handle_frame(frame)


def refused(reply, reason, detail=None):
    return type(reply) is P.Nack and reply.reason == reason and (detail is None or reply.detail == detail)


def upload(host, table):
    assert type(host.send(P.ProfileBegin(len(table)))[0]) is P.Ack
    for i in range(0, len(table), 60):
        assert type(host.send(P.ProfileChunk(i, tuple(table[i : i + 60])))[0]) is P.Ack
    return host.send(P.ProfileEnd(len(table), P.table_crc(table)))[0]


def test_upload_start_stop(core):
    host = Host(core)
    info, _ = host.send(P.GetInfo())
    assert type(info) is P.Info and info.table_points == 0 and info.table_capacity == 100
    assert refused(host.send(P.Start())[0], P.NO_PROFILE)
    table = [0.001 * i for i in range(90)]
    assert type(upload(host, table)) is P.Ack
    assert core.table == pytest.approx(table, abs=1e-7) and core.status() & P.ST_PROFILE_LOADED
    reply, action = host.send(P.Start(loop=True))
    assert type(reply) is P.Ack and action.kind == "start" and action.value is True and core.running
    assert core.status() & P.ST_RUNNING and core.status() & P.ST_LOOP
    for msg in (P.ProfileBegin(10), P.SetGains((1.0, 2.0), (1.0, 1.0), (1.0, 1.0)), P.SetThresholds(0.001, 0.5, 1, 1, 2),
                P.SetImu(250, 2, 1000.0, 100.0, 48), P.Start()):
        assert refused(host.send(msg)[0], P.BUSY), msg
    assert type(host.send(P.SetTelemetry(500))[0]) is P.Ack and core.telemetry_decimation == 20
    reply, action = host.send(P.Stop())
    assert type(reply) is P.Ack and action.kind == "stop" and not core.running


def test_upload_refusals(core):
    host = Host(core)
    assert refused(host.send(P.ProfileBegin(101))[0], P.TOO_LONG, 100)
    assert refused(host.send(P.ProfileBegin(1))[0], P.BAD_VALUE, 0)
    assert refused(host.send(P.ProfileBegin(10, 5000))[0], P.BAD_VALUE, 1)
    assert refused(host.send(P.ProfileChunk(0, (0.0,)))[0], P.OUT_OF_ORDER, 0)
    assert type(host.send(P.ProfileBegin(10))[0]) is P.Ack
    assert refused(host.send(P.ProfileChunk(5, (0.0,)))[0], P.OUT_OF_ORDER, 0)  # a gap: resend from 0
    assert type(host.send(P.ProfileChunk(0, (0.0,) * 6))[0]) is P.Ack
    assert type(host.send(P.ProfileChunk(3, (0.5,) * 3))[0]) is P.Ack  # rewriting is allowed
    assert refused(host.send(P.ProfileChunk(6, (0.0,) * 5))[0], P.TOO_LONG, 10)
    assert refused(host.send(P.ProfileChunk(6, (float("nan"),)))[0], P.BAD_VALUE, 0)
    assert refused(host.send(P.ProfileEnd(10, 0))[0], P.OUT_OF_ORDER, 6)
    assert type(host.send(P.ProfileChunk(6, (0.0,) * 4))[0]) is P.Ack
    assert refused(host.send(P.ProfileEnd(9, 0))[0], P.BAD_VALUE, 10)
    table = [0.0, 0.0, 0.0, 0.5, 0.5, 0.5, 0.0, 0.0, 0.0, 0.0]
    good = P.table_crc(table)
    assert refused(host.send(P.ProfileEnd(10, good ^ 1))[0], P.CHECKSUM, good)
    assert core.table is None
    assert type(host.send(P.ProfileEnd(10, good))[0]) is P.Ack and core.table == table


def test_settings_checked(core):
    host = Host(core)
    assert refused(host.send(P.SetGains((1.0,), (1.0,), (1.0,)))[0], P.BAD_VALUE, 0)
    assert refused(host.send(P.SetGains((1.0, 1.0, 2.0), (1.0,) * 3, (1.0,) * 3))[0], P.BAD_VALUE, 1)
    assert refused(host.send(P.SetGains((1.0, 2.0), (1.0, -1.0), (1.0, 1.0)))[0], P.BAD_VALUE, 1)
    assert type(host.send(P.SetGains((0.5, 2.0, 8.0), (10.0, 12.0, 14.0), (80.0, 90.0, 100.0)))[0]) is P.Ack
    assert core.controller.speeds_rad_s == (0.5, 2.0, 8.0) and core.controller.kp_per_rad == (10.0, 12.0, 14.0)
    assert refused(host.send(P.SetThresholds(0.0, 0.5, 1, 1, 2))[0], P.BAD_VALUE, 0)
    assert refused(host.send(P.SetThresholds(0.001, 0.5, 1, 1, float("inf")))[0], P.BAD_VALUE, 4)
    assert type(host.send(P.SetThresholds(0.002, 0.0, 0.5, 2.0, 1.5))[0]) is P.Ack
    assert core.controller.error_threshold_rad == pytest.approx(0.002) and core.controller.command_limit == 1.5
    for bad, index in ((P.SetImu(300, 2, 1000.0, 100.0, 48), 0), (P.SetImu(250, 3, 1000.0, 100.0, 48), 1),
                       (P.SetImu(250, 2, 900.0, 100.0, 48), 2), (P.SetImu(250, 2, 1000.0, 99.0, 48), 3),
                       (P.SetImu(250, 2, 1000.0, 100.0, 47), 4)):
        assert refused(host.send(bad)[0], P.BAD_VALUE, index)
    reply, action = host.send(P.SetImu(2000, 16, 500.0, 50.0, 9))
    assert type(reply) is P.Ack and action.kind == "imu"
    assert P.status_ranges(core.status()) == (2000, 16) and core.imu_params.accel_bandwidth_hz == pytest.approx(500 / 9)
    assert refused(host.send(P.SetTelemetry(3000))[0], P.BAD_VALUE, 0)
    assert refused(host.send(P.InjectFault(9))[0], P.BAD_VALUE, 0)


def test_repeat_is_answered_not_executed(core):
    host = Host(core)
    upload(host, [0.0, 0.1, 0.2])
    first, action = host.send(P.Start(), seq=42)
    again, action2 = host.send(P.Start(), seq=42)
    assert first == again and type(first) is P.Ack and action.kind == "start" and action2 is None
    assert core.repeats_answered == 1
    # Same seq, another command: not a repeat.
    assert type(host.send(P.Stop(), seq=42)[0]) is P.Ack and not core.running


def test_bad_frames(core):
    good = P.encode_packet(P.Stop(), 7)
    assert core.handle_frame(P.cobs_encode(good[:-1] + bytes([good[-1] ^ 1]))) == (None, None)  # CRC: silence
    body = bytes([2]) + good[1:-2]
    nack, _ = core.handle_frame(P.cobs_encode(body + P.crc16(body).to_bytes(2, "little")))
    assert nack == P.Nack(7, P.STOP, P.VERSION, 1)
    body = bytes([1, P.TELEMETRY, 8, 0]) + bytes(26)
    nack, _ = core.handle_frame(P.cobs_encode(body + P.crc16(body).to_bytes(2, "little")))
    assert nack == P.Nack(8, P.TELEMETRY, P.UNKNOWN_MESSAGE, 0)
    body = bytes([1, P.START, 9, 0])
    nack, _ = core.handle_frame(P.cobs_encode(body + P.crc16(body).to_bytes(2, "little")))
    assert nack == P.Nack(9, P.START, P.BAD_LENGTH, 1)
    hardware = DeviceCore(core.controller, core.imu_params, supports_faults=False, device_kind=P.DEVICE_HARDWARE)
    assert refused(Host(hardware).send(P.InjectFault(P.FAULT_DROP, 3))[0], P.NOT_SUPPORTED)
