"""The firmware (firmware/): its C core against the Python port, its unit tests, its STM32 build.

The replay comparison (tools/firmware_replay.py) feeds the same AS5048A counts
per cycle to the C core (host build, firmware/build/host/replay) and to
twin.rig.controller.SequenceController, on closed-loop twin recordings (regular
and irregular, pitch and roll, one with the datasheet's worst encoder noise)
and on hand-made edge cases, and requires the same step index and slip every
cycle and commands and gains within 1e-5 relative (commands relative to the
size of their two PI terms, see tools/firmware_replay.py compare()). Where
qemu-system-arm is installed, the same core compiled for the Cortex-M4F runs
the same cases on an emulated STM32F405 and must match the host build bit
for bit. Then the protocol vectors through the C side, the C device's replies
against twin.hardware.device.DeviceCore's, and the STM32 link.

Ties. Each side decides its thresholds (error <= er_th, |slope - rps| > v_th,
|mc| > limit) on its own rounding of the compared value, float32 in C, float64
in Python; on a value within that rounding of the threshold both answers are
right and they may differ, after which the runs part. The inputs here are fixed
(seeded recordings, hand-placed edge cases), so the outcome is deterministic,
never flaky, and each case also asserts its inputs stay clear of ties: every
decision's operand lies at least TIE_MARGIN (relative) from its threshold,
over five times the largest float32-vs-float64 difference measured (1.8e-7
relative) and sixteen times float32's unit roundoff (6e-8). If a
change of parameters ever puts a recording on a tie, that assertion says so
and names the cycle, instead of a mismatch that looks like a bug.
"""

from __future__ import annotations

import functools
import json
import re
import shutil
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parent.parent
FIRMWARE = REPO / "firmware"
sys.path.insert(0, str(REPO / "tools"))

import firmware_replay as fr  # noqa: E402

from twin.rig import plant  # noqa: E402
from twin.rig.controller import load_controller  # noqa: E402
from twin.rig.encoder import load_encoder  # noqa: E402

TIE_MARGIN = 1e-6
STM32_FLASH_BYTES = 1024 * 1024  # STM32F405xG: 1 MB flash
STM32_SRAM_BYTES = 128 * 1024    # SRAM1 112 KB + SRAM2 16 KB, contiguous at 0x20000000
STM32_CCM_BYTES = 64 * 1024      # CCM data RAM at 0x10000000
CYCLES_PER_CONTROL_PERIOD = 16800  # 168 MHz / 10 kHz

pytestmark = pytest.mark.skipif(shutil.which("make") is None or shutil.which("gcc") is None,
                                reason="make and a host gcc are needed to build the firmware core")

# name: (axis, wave, seed, encoder noise rms or None for encoder.toml's)
RECORDINGS = {
    "pitch_regular": ("pitch", "regular", 0, None),
    "pitch_irregular": ("pitch", "irregular", 1, None),
    "roll_regular": ("roll", "regular", 0, None),
    "roll_irregular": ("roll", "irregular", 2, None),
    # AS5048A datasheet worst-case noise, 0.06 deg rms: the error hovers near er_th.
    "pitch_irregular_noisy_encoder": ("pitch", "irregular", 0, 1.047e-3),
}
DURATION_S = 20.0


@functools.lru_cache(maxsize=None)
def recording(name: str):
    """A closed-loop twin run's table and encoder counts (seeded, so always the same)."""
    axis, wave, seed, noise = RECORDINGS[name]
    return fr.record_counts(axis, wave, DURATION_S, seed, noise)


def case_inputs(name: str):
    """(table, counts, loop) of a recording or an edge case."""
    if name in RECORDINGS:
        return (*recording(name), False)
    return fr.edge_cases()[name]


def make(*targets: str) -> subprocess.CompletedProcess:
    # PYTHON: the Makefile's scripts run with the interpreter running the tests (python3 on PATH may lack twin's deps)
    return subprocess.run(["make", "-C", str(FIRMWARE), f"PYTHON={sys.executable}", *targets], capture_output=True, text=True)


@pytest.fixture(scope="module")
def replay_exe() -> Path:
    r = make("host")
    assert r.returncode == 0, r.stdout + r.stderr
    return FIRMWARE / "build" / "host" / "replay"


def run_both(tmp: Path, table, counts, loop: bool, exe: Path):
    fr.write_table_csv(tmp / "table.csv", table)
    fr.write_counts_csv(tmp / "encoder.csv", counts)
    # Python reads back the files it wrote, so both sides parse the same text.
    table = fr.read_column(tmp / "table.csv", "angle_rad")
    py = fr.replay_python(table, counts, loop=loop)
    c = fr.replay_c(tmp / "table.csv", tmp / "encoder.csv", loop=loop, exe=exe)
    return py, c, fr.compare(py, c)


def assert_agree(r: dict) -> None:
    for decision, (margin, cycle) in r["closest"].items():
        assert margin >= TIE_MARGIN, (f"input holds a near-tie: the {decision} decision at cycle {cycle} is "
                                      f"{margin:.2g} (relative) from its threshold; float32 and float64 may "
                                      "legitimately disagree there; choose other inputs")
    assert fr.agree(r), fr.summary(r)


def test_core_unit_tests_pass():
    r = make("test")
    assert r.returncode == 0, r.stdout + r.stderr
    assert re.search(r"test_core: \d+ checks, 0 failures", r.stdout), r.stdout


def test_header_is_generated_from_the_assets(replay_exe):
    text = (FIRMWARE / "build" / "gen" / "twin_params.h").read_text()
    assert "GENERATED by tools/gen_firmware_params.py" in text

    f32 = lambda x: float(np.float32(x))  # noqa: E731

    def scalar(name):  # the C compiler reads the literal as a float32: so do we
        return f32(float(re.search(rf"#define {name} ([-0-9.e+]+)f?u?\b", text).group(1)))

    def array(name):
        body = re.search(rf"#define {name} \{{(.*)\}}", text).group(1)
        return [f32(float(x.strip().rstrip("f"))) for x in body.split(",")]

    motor = plant.load_motor()
    p = load_controller(command_limit=plant.command_limit(motor))
    assert scalar("TWIN_COMMAND_LIMIT") == f32(plant.command_limit(motor))
    assert scalar("TWIN_ERROR_THRESHOLD_RAD") == f32(p.error_threshold_rad)
    assert scalar("TWIN_VELOCITY_THRESHOLD_RAD_S") == f32(p.velocity_threshold_rad_s)
    assert scalar("TWIN_CONTROL_PERIOD_S") == f32(p.control_period_s)
    assert scalar("TWIN_STEP_CYCLES") == p.step_cycles and scalar("TWIN_VELOCITY_CYCLES") == p.velocity_cycles
    assert array("TWIN_SPEEDS_RAD_S") == [f32(x) for x in p.speeds_rad_s]
    assert array("TWIN_KP_PER_RAD") == [f32(x) for x in p.kp_per_rad]
    assert array("TWIN_KI_PER_RAD_S") == [f32(x) for x in p.ki_per_rad_s]
    assert scalar("TWIN_ENCODER_STEP_RAD") == f32(load_encoder().step_rad)


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(RECORDINGS))
def test_replay_of_twin_recordings_matches(name, replay_exe, tmp_path):
    table, counts = recording(name)
    py, c, r = run_both(tmp_path, table, counts, False, replay_exe)
    assert_agree(r)
    assert r["cycles_c"] >= len(table) * 100  # the whole profile, every step, was replayed
    assert c["step_index"][-1] == len(table) - 1


@pytest.mark.parametrize("name", sorted(fr.edge_cases()))
def test_replay_of_edge_cases_matches(name, replay_exe, tmp_path):
    table, counts, loop = fr.edge_cases()[name]
    py, c, r = run_both(tmp_path, table, counts, loop, replay_exe)
    assert_agree(r)
    idx, mc, limit = c["step_index"], c["command"], float(np.float32(fr.firmware_params().command_limit))
    # ...and each case exercises what its name says.
    if name == "never_reaches_threshold":
        assert np.all(idx[101:] == 1) and c["slip_cycles"][-1] == len(counts) - 200
        assert np.count_nonzero(np.abs(mc) == limit) > 1000  # wound up into the limit, then held there
    elif name == "saturation":
        assert np.any(mc == limit) and np.any(mc == -limit) and idx[-1] == len(table) - 1
    elif name == "end_of_table":
        assert len(idx) == 400 and idx[-1] == 3  # done after 4 steps, though 1000 readings were given
    elif name == "end_of_table_loop":
        assert len(idx) == len(counts) and np.count_nonzero(np.diff(idx) < 0) >= 2  # restarted at tps[0]
    elif name == "encoder_wrap":
        assert np.any(counts >= 8192) and np.any(counts < 8192) and np.any(np.abs(mc) == limit)
    elif name == "fuzz":
        assert idx[-1] == len(table) - 1 and c["slip_cycles"][-1] > 0  # every step, some waiting on er_th


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(RECORDINGS) + sorted(fr.edge_cases()))
def test_target_code_on_qemu_is_bit_identical_to_the_host_build(name, replay_exe, tmp_path):
    """The core compiled for the Cortex-M4F (the firmware's flags), run on QEMU's
    netduinoplus2 (an STM32F405): the same float32 results, bit for bit, as the
    host build the Python comparison holds to 1e-5."""
    if shutil.which("arm-none-eabi-gcc") is None or shutil.which("qemu-system-arm") is None:
        pytest.skip("needs arm-none-eabi-gcc and qemu-system-arm (apt-get install qemu-system-arm); "
                    "the host-build comparison above does not")
    r = make("qemu")
    assert r.returncode == 0, r.stdout + r.stderr
    table, counts, loop = case_inputs(name)
    fr.write_table_csv(tmp_path / "table.csv", table)
    fr.write_counts_csv(tmp_path / "encoder.csv", counts)
    host = fr.replay_c(tmp_path / "table.csv", tmp_path / "encoder.csv", loop=loop, exe=replay_exe)
    target = fr.replay_qemu(fr.read_column(tmp_path / "table.csv", "angle_rad"), counts, loop=loop)
    assert fr.bit_identical(host, target)
    assert 0 < target["instructions"].max() < CYCLES_PER_CONTROL_PERIOD  # the cycle's instructions, measured


def test_stm32_build_links_and_fits():
    if shutil.which("arm-none-eabi-gcc") is None:
        pytest.skip("arm-none-eabi-gcc not installed (apt-get install gcc-arm-none-eabi "
                    "libnewlib-arm-none-eabi; .ci/run installs it)")
    r = make("stm32")
    assert r.returncode == 0, r.stdout + r.stderr
    elf = FIRMWARE / "build" / "stm32" / "twin.elf"
    out = subprocess.run(["arm-none-eabi-size", "-A", "-d", str(elf)], capture_output=True, text=True, check=True).stdout
    sections = {}
    for line in out.splitlines():
        m = re.match(r"^(\.\S+)\s+(\d+)\s+(\d+)", line)
        if m:
            sections[m.group(1)] = (int(m.group(2)), int(m.group(3)))

    def total(region_lo, region_hi, names=None):
        return sum(size for name, (size, addr) in sections.items()
                   if region_lo <= addr < region_hi and (names is None or name in names))

    vectors = sections[".isr_vector"]
    assert vectors[1] == 0x08000000  # the vector table where the F405 boots from flash
    flash = total(0x08000000, 0x08100000) + sections.get(".data", (0, 0))[0]  # .data's load image is in flash
    sram = total(0x20000000, 0x20020000)
    ccm = total(0x10000000, 0x10010000)
    assert 0 < flash <= STM32_FLASH_BYTES
    assert sram <= STM32_SRAM_BYTES
    assert ccm <= STM32_CCM_BYTES
    m = re.search(r"worst-case cycle estimate: (\d+) cycles of (\d+)", r.stdout)
    assert m, r.stdout
    assert int(m.group(2)) == CYCLES_PER_CONTROL_PERIOD and int(m.group(1)) < CYCLES_PER_CONTROL_PERIOD


# ---- the protocol: tests/vectors/protocol_vectors.json through the C side ----------------

VECTORS = REPO / "tests" / "vectors" / "protocol_vectors.json"
# PROTOCOL.md section 2.1: the C codes of the error kinds.
ERROR_CODES = {"cobs": 1, "too_short": 2, "too_long": 3, "crc": 4, "version": 5, "unknown_message": 6, "length": 7}


def f32_text(x: float) -> str:
    """A float as protocol_vectors.c reads and writes it: its binary32 bits."""
    return "x%08x" % struct.unpack("<I", struct.pack("<f", x))[0]


def field_text(v) -> str:
    if isinstance(v, bool):
        return "1" if v else "0"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return f32_text(v)
    return ",".join(f32_text(x) for x in v)


def snake(name: str) -> str:
    return re.sub(r"(?<!^)(?=[A-Z])", "_", name).lower()


def run_vector_tool(lines: list[str]) -> list[str]:
    exe = FIRMWARE / "build" / "host" / "protocol_vectors"
    r = subprocess.run([str(exe)], input="\n".join(lines) + "\n", capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    out = r.stdout.splitlines()
    assert len(out) == len(lines), r.stdout
    return out


@pytest.fixture(scope="module")
def vectors(replay_exe):  # replay_exe: `make host` has built protocol_vectors too
    if not VECTORS.exists():
        pytest.fail(f"{VECTORS} missing: the protocol's test vectors are written by tools/protocol_vectors.py")
    return json.loads(VECTORS.read_text())


def test_protocol_vectors_crc_cobs_and_table_crc(vectors):
    lines, expect = [], []
    for v in vectors["crc16_ccitt_false"]:
        lines.append(f"crc {v['data_hex'] or '-'}")
        expect.append(str(v["crc"]))
    for v in vectors["cobs"]:
        lines.append(f"cobs_encode {v['raw_hex'] or '-'}")
        expect.append(v["encoded_hex"] or "-")
        lines.append(f"cobs_decode {v['encoded_hex']}")
        expect.append(v["raw_hex"] or "-")
    for v in vectors["table_crc"]:
        lines.append("table_crc " + (field_text(v["angles_rad"]) or "-"))
        expect.append(str(v["crc"]))
    assert run_vector_tool(lines) == expect


def test_protocol_vectors_frames_encode_and_decode_identically(vectors):
    lines = []
    for v in vectors["frames"]:
        fields = " ".join(f"{k}={field_text(x)}" for k, x in v["fields"].items())
        lines.append(f"encode {v['msg_id']} {v['seq']} {fields}".rstrip())
        lines.append(f"decode {v['frame_hex'][:-2]}")  # without the 0x00 terminator
    out = run_vector_tool(lines)
    for i, v in enumerate(vectors["frames"]):
        assert out[2 * i] == f"{v['packet_hex']} {v['frame_hex']}", v["name"]
        words = out[2 * i + 1].split()
        assert words[:3] == ["ok", str(v["msg_id"]), str(v["seq"])], (v["name"], out[2 * i + 1])
        decoded = dict(w.split("=", 1) for w in words[3:])
        assert decoded == {k: field_text(x) for k, x in v["fields"].items()}, v["name"]


def test_protocol_vectors_invalid_frames_and_stream(vectors):
    lines = [f"decode {v['frame_hex']}" for v in vectors["invalid_frames"]]
    lines.append(f"stream {vectors['stream']['bytes_hex']}")
    out = run_vector_tool(lines)
    for v, got in zip(vectors["invalid_frames"], out):
        assert got == f"error {ERROR_CODES[v['error']]}", v["name"]
    ids = {snake(v["message"]): v["msg_id"] for v in vectors["frames"]}
    expect = []
    for e in vectors["stream"]["expect"]:
        kind, what = e.split(":")
        expect.append(f"error:{ERROR_CODES[what]}" if kind == "error" else f"frame:{ids[what]}")
    assert out[-1] == " ".join(expect)


def test_device_replies_match_the_python_device_core(replay_exe):
    """The firmware's command handling (core/device.c) against twin.hardware.device.DeviceCore:
    the same frames in, the same replies (byte for byte, seq aside) and actions out."""
    from twin.sensor import imu_config
    from twin.hardware import protocol as P
    from twin.hardware.device import DeviceCore

    def raw(msg_id, payload, seq, version=1):  # a packet the encoder would refuse to build
        body = bytes([version, msg_id]) + struct.pack("<H", seq) + payload
        return P.cobs_encode(body + struct.pack("<H", P.crc16(body)))

    table = [0.0, 0.01, -0.02, 0.03, 0.5]
    gains = P.SetGains((0.05, 1.0, 15.0), (10.0, 12.0, 20.0), (85.0, 120.0, 335.0))
    cmds = [
        P.GetInfo(), P.Start(), P.ProfileBegin(1), P.ProfileBegin(20000), P.ProfileBegin(5, 20000), P.ProfileBegin(5),
        P.ProfileChunk(1, (0.0,)), P.ProfileChunk(0, tuple(table[:3])), P.ProfileChunk(3, (0.03, float("nan"))),
        P.ProfileChunk(2, tuple(table[:5])), P.ProfileChunk(3, tuple(table[3:])), P.ProfileEnd(4, 0),
        P.ProfileEnd(5, 1234), P.ProfileEnd(5, P.table_crc(table)), P.ProfileChunk(0, (0.0,)),
        P.SetGains((1.0,), (1.0,), (1.0,)), P.SetGains((0.05, 0.04), (1.0, 1.0), (1.0, 1.0)),
        P.SetGains((0.05, 1.0), (1.0, -1.0), (1.0, 1.0)), gains,
        P.SetThresholds(0.001, 0.5, 1.0, 0.0, 2.0), P.SetThresholds(0.001, 0.0, 1.0, 1.0, 2.0),
        P.SetImu(300, 2, 1000.0, 100.0, 48), P.SetImu(250, 2, 1000.0, 100.0, 47), P.SetImu(2000, 16, 62.5, 400.0, 3),
        P.SetTelemetry(3), P.SetTelemetry(2000, True), P.InjectFault(1, 1, 0.0), P.GetInfo(),
        P.Start(loop=True), "repeat", P.ProfileBegin(5), P.SetImu(250, 2, 1000.0, 100.0, 48), P.Start(),
        P.SetTelemetry(1000), P.GetInfo(), P.Stop(), P.Stop(), P.Start(), P.Ack(1, 2),
    ]
    frames = []
    for seq, m in enumerate(cmds, start=100):
        frames.append(frames[-1] if m == "repeat" else P.encode_frame(m, seq)[:-1])
    frames += [
        raw(P.STOP, b"\x00", 500),                  # BAD_LENGTH, detail 0
        raw(P.SET_IMU, b"\x00" * 11, 501),          # BAD_LENGTH, detail 12
        raw(0x42, b"", 502),                        # UNKNOWN_MESSAGE
        raw(P.STOP, b"", 503, version=2),           # VERSION, detail 1
        P.encode_frame(P.Stop(), 504)[:-2] + b"\x01",  # bad CRC: no reply
        b"\x05\x01\x02",                            # bad COBS: no reply
    ]
    out = run_vector_tool([f"device {f.hex()}" for f in frames])
    core = DeviceCore(fr.firmware_params(), imu_config.load_imu(), table_capacity=16384, telemetry_rate_hz=1000,
                      device_kind=P.DEVICE_HARDWARE, supports_faults=False)
    actions = {None: 0, "start": 1, "stop": 2, "imu": 3, "telemetry": 4}
    for frame, got in zip(frames, out):
        reply, action = core.handle_frame(frame)
        want = ("none" if reply is None else f"reply {P.encode_packet(reply, 0).hex()}") + \
            f" action {actions[action.kind if action else None]}"
        assert got == want, (P.decode_frame(frame) if reply is not None else frame.hex(), reply)
