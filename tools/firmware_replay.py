"""Replay encoder readings through the Python port and the C firmware core, and compare.

    python tools/firmware_replay.py record --axis pitch --profile regular --out DIR
        closed-loop twin run (Python controller, MuJoCo plant); writes DIR/table.csv
        (angle_rad per 10 ms step) and DIR/encoder.csv (the AS5048A count per cycle)
    python tools/firmware_replay.py edge --out DIR
        the hand-made edge cases (edge_cases()), one folder each
    python tools/firmware_replay.py run DIR/table.csv DIR/encoder.csv --out py.csv
        the Python port (twin.rig.controller.SequenceController) on those readings
    python tools/firmware_replay.py compare DIR/table.csv DIR/encoder.csv
        both (the C side is firmware/build/host/replay, `make -C firmware host`),
        prints the step-index mismatches and the largest command difference
    python tools/firmware_replay.py qemu DIR/table.csv DIR/encoder.csv
        the C core as compiled for the STM32 (`make -C firmware qemu`) on QEMU's
        netduinoplus2 against the host build: bit-identical or not, and the
        instructions sc_step executes per cycle (QEMU -icount)

Both sides write cycle,step_index,command,tkp,tki,slip_cycles per control cycle
and stop where the controller is done (the end of the table, unless --loop).

What the two sides are given. The firmware holds its table, its parameters and
its encoder angle as float32; so that both controllers solve the same problem,
the Python port is given exactly those values (the float32 table, the float32
parameters of firmware/build/gen/twin_params.h, and the encoder angle
float32(count) * float32(2 pi / 2^14) that firmware/core/as5048a.c computes)
and then runs in its own float64. What is left is the arithmetic: float32
against float64. `--twin-inputs` gives the Python port the twin's own float64
values instead (TOML parameters, Encoder.read's angle), for comparison.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import subprocess
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from twin.sea import profile  # noqa: E402
from twin.rig import loop, plant
from twin.rig.controller import ControllerParams, SequenceController, load_controller  # noqa: E402
from twin.rig.encoder import Encoder, load_encoder  # noqa: E402
from twin.errors import InputError  # noqa: E402

C_REPLAY = REPO / "firmware" / "build" / "host" / "replay"
QEMU_REPLAY = REPO / "firmware" / "build" / "qemu" / "replay.elf"
QEMU_RECORD = np.dtype([("cs", "<u4"), ("mc", "<f4"), ("tkp", "<f4"), ("tki", "<f4"), ("slip", "<i4"),
                        ("instructions", "<u4")])
COLUMNS = ("cycle", "step_index", "command", "tkp", "tki", "slip_cycles")
COUNTS = 1 << 14  # AS5048A (encoder.toml bits = 14)
# Relative command tolerance of the acceptance (float32 has a 6e-8 unit roundoff;
# the Python port is float64).
COMMAND_RTOL = 1e-5


def firmware_params() -> ControllerParams:
    """The parameters the firmware header is generated from: controller.toml,
    gains.toml, and the motor's command limit, as twin.run uses them."""
    motor = plant.load_motor()
    return load_controller(command_limit=plant.command_limit(motor), torque_per_command_n_m=plant.torque_per_command(motor))


def float32_params(p: ControllerParams) -> ControllerParams:
    """Every float of p rounded to float32: the values the generated header holds."""
    def r(v):
        if isinstance(v, float):
            return float(np.float32(v))
        if isinstance(v, tuple):
            return tuple(float(np.float32(x)) for x in v)
        return v
    return dataclasses.replace(p, **{f.name: r(getattr(p, f.name)) for f in dataclasses.fields(p)})


def encoder_angles(counts: np.ndarray, float32_inputs: bool = True) -> np.ndarray:
    """The angle the controller sees for each count, as Encoder.read: the count as a
    signed angle; in float32 as firmware/core/as5048a.c, or in the twin's float64."""
    c = np.asarray(counts, dtype=np.int64)
    if np.any((c < 0) | (c >= COUNTS)):
        raise InputError(f"encoder counts must lie in 0..{COUNTS - 1}")
    signed = np.where(c >= COUNTS // 2, c - COUNTS, c)
    step = 2.0 * math.pi / COUNTS
    if float32_inputs:
        return (signed.astype(np.float32) * np.float32(step)).astype(np.float64)
    return signed * step


class TieWatch(SequenceController):
    """The Python port, unchanged, plus a record of how close each decision came to a tie.

    The C core decides on float32 values, the Python port on float64 ones; two
    decisions can legitimately differ only when the compared value lies within
    its rounding error of the threshold. Before each decision this computes
    (with the port's own formulas) the distance to the threshold relative to
    the size of the compared value, so a test can show its inputs hold no such
    tie:
      threshold: |  error - er_th  | / er_th                (Alg. 1 line 17, signed)
      velocity:  | |slope - rps| - v_th | / max(|slope|, |rps|)   (Alg. 2)
      limit:     |  |mc| - limit  | / (|tkp error| + |tki int|)    (Constrained)
    and `scale`, the size of the command's terms, the yardstick of its
    rounding: a PI sum that cancels towards zero has no relative precision,
    and neither has an integral whose errors cancel (a noisy encoder jittering
    by a count about its target), so the integral's term counts with the sum
    of the |error| it added up since its last reset.
    """

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.margins = {"threshold": [], "velocity": [], "limit": []}  # (relative margin, cycle)
        self.scale = 0.0
        self.abs_integral = 0.0  # sum of |error| since the integral's last reset

    def update_pi_parameter(self, cp: float) -> None:
        remaining_s = max(self.p.step_period_s - self.apd * self._dt, self._dt)
        slope = (self.tps[self.cs] - cp) / remaining_s
        size = max(abs(slope), abs(self.rps))
        if size > 0:
            gap = abs(abs(slope - self.rps) - self.p.velocity_threshold_rad_s)
            self.margins["velocity"].append((gap / size, self.cycles))
        super().update_pi_parameter(cp)

    def step(self, cp: float) -> float:
        error = self.tps[self.cs] - cp
        advance = error <= self.p.error_threshold_rad and self.apd >= self._sq_th
        if self.apd >= self._sq_th:
            gap = abs(error - self.p.error_threshold_rad)
            self.margins["threshold"].append((gap / self.p.error_threshold_rad, self.cycles))
        integral = (0.0 if advance else self.integral) + error
        self.abs_integral = (0.0 if advance else self.abs_integral) + abs(error)
        cycle = self.cycles
        mc = super().step(cp)
        p_term, i_term = self.tkp * error, self.tki * integral  # gains as step() used them
        terms = abs(p_term) + abs(i_term)
        if terms > 0:
            self.margins["limit"].append((abs(abs(p_term + i_term) - self.p.command_limit) / terms, cycle))
        self.scale = max(abs(mc), abs(p_term) + abs(self.tki) * self.abs_integral)
        return mc

    def closest(self) -> dict[str, tuple[float, int]]:
        """The smallest relative margin of each decision and its cycle ((inf, -1) if none)."""
        return {k: min(v) if v else (math.inf, -1) for k, v in self.margins.items()}


def replay_python(table_rad, counts, loop: bool = False, float32_inputs: bool = True,
                  params: ControllerParams | None = None) -> dict:
    """The Python port on encoder counts, one step() per count, until done.

    Returns the COLUMNS as arrays, plus `scale` (the command's term size per
    cycle) and `closest` (TieWatch.closest()).
    """
    p = params if params is not None else firmware_params()
    table = np.asarray(table_rad, dtype=np.float64)
    if float32_inputs:
        p = float32_params(p)
        table = table.astype(np.float32).astype(np.float64)
    cps = encoder_angles(counts, float32_inputs).tolist()
    c = TieWatch(p, table, loop=loop)
    rows = []
    for k, cp in enumerate(cps):
        if c.done:
            break
        mc = c.step(cp)
        rows.append((k, c.cs, mc, c.tkp, c.tki, c.slip_cycles, c.scale))
    out = np.array(rows, dtype=np.float64).reshape(-1, len(COLUMNS) + 1)
    res = {name: out[:, i] for i, name in enumerate(COLUMNS)}
    res["scale"] = out[:, -1]
    res["closest"] = c.closest()
    return res


def record_counts(axis: str, wave: str, duration_s: float, seed: int = 0,
                  encoder_noise_rms_rad: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """A closed-loop twin run (Python controller on the MuJoCo plant, as twin.run):
    the profile's table and the encoder count of every cycle."""
    motor = plant.load_motor()
    params = firmware_params()
    prof = profile.model_profile(axis, wave, duration_s, seed)
    enc_params = load_encoder()
    if encoder_noise_rms_rad is not None:
        enc_params = dataclasses.replace(enc_params, noise_rms_rad=encoder_noise_rms_rad)
    model = plant.build_model(axis, motor, plant.load_mount())
    encoder = Encoder(enc_params, np.random.default_rng(seed))
    controller = SequenceController(params, prof.angle_rad)
    trace = loop.run_loop(model, controller, encoder, motor, trace_every=1,
                          initial_angle_rad=float(prof.angle_rad[0]))
    # encoder_rad is count * step exactly (Encoder.read), so rounding recovers the count.
    counts = np.round(trace.column("encoder_rad") / enc_params.step_rad).astype(np.int64) % COUNTS
    return prof.angle_rad, counts


STEP_RAD = 2.0 * math.pi / COUNTS


def count_of(angle_rad: float) -> int:
    """The AS5048A count nearest to an angle (twin.rig.encoder's rounding)."""
    return int(math.floor(angle_rad / STEP_RAD + 0.5)) % COUNTS


def toy_closed_loop(table_rad, cycles: int, loop: bool = False) -> np.ndarray:
    """Encoder counts of a crude rotor driven by the Python port: a first-order
    velocity lag (10.83 rad/s per unit of command, eq. 16's DC gain, with a 5 ms
    time constant), much faster to saturate than the twin. Only a source of
    readings that saturate and overshoot; the replay itself is open loop."""
    c = SequenceController(firmware_params(), np.asarray(table_rad, dtype=float), loop=loop)
    dt, gain, tau = 1e-4, 10.83, 5e-3
    angle, vel = float(table_rad[0]), 0.0
    counts = []
    for _ in range(cycles):
        if c.done:
            break
        k = count_of(angle)
        counts.append(k)
        mc = c.step(float(encoder_angles([k])[0]))
        vel += dt / tau * (gain * mc - vel)
        angle += dt * vel
    return np.array(counts, dtype=np.int64)


def edge_cases() -> dict[str, tuple[np.ndarray, np.ndarray, bool]]:
    """Hand-made inputs: name -> (table_rad, counts, loop). Targets and readings are
    placed so that no decision lies near its threshold (TieWatch checks it)."""
    cases = {}
    # A step that never reaches its threshold: on target for step 0 (advancing in
    # cycle 101), then stuck 20 mrad short of step 1 (0.05 rad). The step waits, the
    # slip grows, T_s stays at its one-period bound, the slope (200 rad/s) takes
    # the top gains, the integral winds up until the command saturates, and
    # anti-windup then holds it.
    table = np.array([0.0, 0.05, 0.1, 0.15, 0.2])
    counts = np.array([count_of(0.0)] * 101 + [count_of(0.03)] * 4899)
    cases["never_reaches_threshold"] = (table, counts, False)
    # Saturation both ways: +-0.3 rad steps tracked by the toy rotor, which
    # saturates, overshoots against the saturated command (the anti-windup
    # branch that integrates) and waits for the threshold.
    table = np.array([0.3 if i % 2 else -0.3 for i in range(30)])
    cases["saturation"] = (table, toy_closed_loop(table, 20000), False)
    # The end of the table: readings on the nearest count of the scheduled target,
    # one cycle late (a step advances in the 101st cycle, on the old target's
    # reading); 1000 readings but the controller is done after 4 steps of 100 cycles.
    table = np.array([0.01, 0.02, 0.02, 0.03])
    on_time = np.array([count_of(table[min(max(k - 1, 0) // 100, 3)]) for k in range(1000)])
    cases["end_of_table"] = (table, on_time, False)
    # The same with loop: the table restarts after its last step (the firmware's mode).
    looped = np.array([count_of(table[(max(k - 1, 0) // 100) % 4]) for k in range(1000)])
    cases["end_of_table_loop"] = (table, looped, True)
    # Readings across the AS5048A's wrap at pi (count 8192 = -pi): the angle jumps
    # by 2 pi between neighbouring counts, the error with it.
    table = np.array([3.10, 3.12, 3.135, 3.13, 3.12])
    cases["encoder_wrap"] = (table, np.array([8192 + (k // 37) % 7 - 3 for k in range(500)]), False)
    # Fuzz: a random-walk table, and readings scattered +-1.5 mrad (rms) around the
    # target of the step the Python port is on (a noisy ideal follower), so that
    # the error straddles er_th (1 mrad) at nearly every step boundary.
    rng = np.random.default_rng(42)
    table = np.cumsum(rng.normal(0.0, 0.01, 200))
    follower = SequenceController(firmware_params(), table)
    noisy = []
    while not follower.done and len(noisy) < 40000:
        k = count_of(table[follower.cs] + rng.normal(0.0, 1.5e-3))
        noisy.append(k)
        follower.step(float(encoder_angles([k])[0]))
    cases["fuzz"] = (table, np.array(noisy), False)
    return cases


def write_table_csv(path: Path, table_rad) -> None:
    """angle_rad per step, each written as its float32 value (9 significant digits
    identify a float32, so strtof and numpy both read back that value)."""
    vals = np.asarray(table_rad, dtype=np.float32)
    Path(path).write_text("angle_rad\n" + "".join(f"{float(v):.9g}\n" for v in vals))


def write_counts_csv(path: Path, counts) -> None:
    Path(path).write_text("count\n" + "".join(f"{int(c)}\n" for c in counts))


def read_column(path: Path, name: str) -> np.ndarray:
    with open(path) as f:
        header = f.readline().strip().split(",")
    if name not in header:
        raise InputError(f"{path}: no column named {name}")
    return np.loadtxt(path, delimiter=",", skiprows=1, usecols=header.index(name), ndmin=1)


def write_result_csv(path: Path, res: dict[str, np.ndarray]) -> None:
    with open(path, "w") as f:
        f.write(",".join(COLUMNS) + "\n")
        for row in zip(*(res[c] for c in COLUMNS)):
            f.write(f"{int(row[0])},{int(row[1])},{row[2]!r},{row[3]!r},{row[4]!r},{int(row[5])}\n")


def read_result_csv(text: str) -> dict[str, np.ndarray]:
    lines = text.splitlines()
    if not lines or lines[0].split(",") != list(COLUMNS):
        raise InputError("replay output has an unexpected header: " + (lines[0] if lines else "(empty)"))
    data = np.array([[float(x) for x in ln.split(",")] for ln in lines[1:] if ln], dtype=np.float64)
    data = data.reshape(-1, len(COLUMNS))
    res = {name: data[:, i] for i, name in enumerate(COLUMNS)}
    for name in ("command", "tkp", "tki"):  # written as float32 (9 digits): read back exactly that float32
        res[name] = res[name].astype(np.float32).astype(np.float64)
    return res


def replay_c(table_csv: Path, counts_csv: Path, loop: bool = False, exe: Path = C_REPLAY) -> dict[str, np.ndarray]:
    """The C core (host build) on the same files."""
    if not Path(exe).exists():
        raise InputError(f"{exe} not built: run `make -C firmware host`")
    cmd = [str(exe)] + (["--loop"] if loop else []) + [str(table_csv), str(counts_csv)]
    r = subprocess.run(cmd, capture_output=True, text=True)
    if r.returncode != 0:
        raise InputError(f"C replay failed ({r.returncode}): {r.stderr.strip()}")
    return read_result_csv(r.stdout)


def replay_qemu(table_rad, counts, loop: bool = False, elf: Path = QEMU_REPLAY) -> dict[str, np.ndarray]:
    """The core as compiled for the Cortex-M4F (firmware/qemu/replay_qemu.c), run on
    QEMU's netduinoplus2 (an STM32F405), with the instructions sc_step executed per cycle."""
    import shutil
    import tempfile

    if shutil.which("qemu-system-arm") is None:
        raise InputError("qemu-system-arm not installed (apt-get install qemu-system-arm)")
    if not Path(elf).exists():
        raise InputError(f"{elf} not built: run `make -C firmware qemu`")
    table = np.asarray(table_rad, dtype="<f4")
    c = np.asarray(counts, dtype="<u2")
    with tempfile.TemporaryDirectory() as d:
        with open(Path(d) / "replay_in.bin", "wb") as f:
            f.write(b"TWRP" + np.array([len(table), int(loop), len(c)], dtype="<u4").tobytes())
            f.write(table.tobytes() + c.tobytes())
        r = subprocess.run(["qemu-system-arm", "-M", "netduinoplus2", "-nographic", "-semihosting",
                            "-icount", "shift=0", "-kernel", str(elf)], cwd=d, capture_output=True, text=True,
                           timeout=300)
        if r.returncode != 0:
            raise InputError(f"QEMU replay failed ({r.returncode}): {r.stderr.strip()[-300:]}")
        rec = np.fromfile(Path(d) / "replay_out.bin", dtype=QEMU_RECORD)
    return {"cycle": np.arange(len(rec), dtype=np.float64), "step_index": rec["cs"].astype(np.float64),
            "command": rec["mc"].astype(np.float64), "tkp": rec["tkp"].astype(np.float64),
            "tki": rec["tki"].astype(np.float64), "slip_cycles": rec["slip"].astype(np.float64),
            "instructions": rec["instructions"]}


def bit_identical(a: dict, b: dict) -> bool:
    """Two C runs (host build, target build) give the very same values every cycle."""
    return len(a["cycle"]) == len(b["cycle"]) and all(
        np.array_equal(np.asarray(a[k], dtype=np.float32), np.asarray(b[k], dtype=np.float32))
        for k in ("step_index", "command", "tkp", "tki", "slip_cycles"))


def compare(py: dict, c: dict[str, np.ndarray]) -> dict:
    """Where the C core and the Python port agree, cycle by cycle.

    Commands are compared relative to their size, `scale` = max(|mc|, |tkp error|
    + |tki| sum |error|) from the Python side (the sum over the errors the integral
    added since its reset): the rounding of a sum is relative to its terms, so
    a command that cancels towards zero is held to 1e-5 of its terms,
    not of itself (which no floating point could give). `max_rel_to_command`
    gives the plain |mc|-relative figure too, for the report.
    """
    n_py, n_c = len(py["cycle"]), len(c["cycle"])
    n = min(n_py, n_c)

    def rel(a, b, size):
        d = np.abs(a - b)
        return np.where(size > 0, d / np.where(size > 0, size, 1.0), np.where(d > 0, np.inf, 0.0))

    idx_bad = np.flatnonzero(py["step_index"][:n] != c["step_index"][:n])
    slip_bad = np.flatnonzero(py["slip_cycles"][:n] != c["slip_cycles"][:n])
    diff = np.abs(c["command"][:n] - py["command"][:n])
    rel_cmd = rel(c["command"][:n], py["command"][:n], py["scale"][:n])
    rel_own = rel(c["command"][:n], py["command"][:n], np.abs(py["command"][:n]))
    rel_kp = rel(c["tkp"][:n], py["tkp"][:n], np.abs(py["tkp"][:n]))
    rel_ki = rel(c["tki"][:n], py["tki"][:n], np.abs(py["tki"][:n]))
    worst = int(np.argmax(rel_cmd)) if n else -1
    return {
        "cycles_python": n_py,
        "cycles_c": n_c,
        "index_mismatches": int(idx_bad.size),
        "first_index_mismatch": int(idx_bad[0]) if idx_bad.size else None,
        "slip_mismatches": int(slip_bad.size),
        "max_abs_command_diff": float(diff.max()) if n else 0.0,
        "max_rel_command_diff": float(rel_cmd[worst]) if n else 0.0,
        "worst_cycle": worst,
        "worst_command": float(py["command"][worst]) if n else 0.0,
        "max_rel_to_command": float(rel_own.max()) if n else 0.0,
        "cycles_over_rtol_of_command": int(np.count_nonzero(rel_own > COMMAND_RTOL)),
        "largest_command_over_rtol": float(np.abs(py["command"][:n])[rel_own > COMMAND_RTOL].max(initial=0.0)),
        "max_rel_gain_diff": float(max(rel_kp.max(), rel_ki.max())) if n else 0.0,
        "saturated_cycles": int(np.count_nonzero(np.abs(py["command"][:n]) >= float(np.float32(firmware_params().command_limit)))),
        "closest": py["closest"],
    }


def agree(r: dict) -> bool:
    """The acceptance: same length, same step index and slip every cycle, commands and gains within COMMAND_RTOL."""
    return (r["cycles_python"] == r["cycles_c"] and r["index_mismatches"] == 0 and r["slip_mismatches"] == 0
            and r["max_rel_command_diff"] <= COMMAND_RTOL and r["max_rel_gain_diff"] <= COMMAND_RTOL)


def summary(r: dict) -> str:
    cl = ", ".join(f"{k} {v[0]:.2g} (cycle {v[1]})" for k, v in r["closest"].items())
    return (f"cycles: python {r['cycles_python']}, C {r['cycles_c']}; step-index mismatches {r['index_mismatches']}"
            + (f" (first at cycle {r['first_index_mismatch']})" if r["index_mismatches"] else "")
            + f"; slip mismatches {r['slip_mismatches']}\n"
            f"command: max |C - Python| {r['max_abs_command_diff']:.3g}; max relative to its terms "
            f"{r['max_rel_command_diff']:.3g} (cycle {r['worst_cycle']}, command {r['worst_command']:.6g}); "
            f"relative to |command| itself {r['max_rel_to_command']:.3g} ({r['cycles_over_rtol_of_command']} cycles over "
            f"{COMMAND_RTOL:g}, the largest of them |command| {r['largest_command_over_rtol']:.3g}); "
            f"gains {r['max_rel_gain_diff']:.3g}; "
            f"saturated cycles {r['saturated_cycles']}\n"
            f"closest to a tie (relative margin): {cl}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python tools/firmware_replay.py", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="cmd", required=True)
    rec = sub.add_parser("record", help="record a closed-loop twin run's table and encoder counts")
    rec.add_argument("--axis", default="pitch")
    rec.add_argument("--profile", default="regular", help="regular or irregular")
    rec.add_argument("--duration", type=float, default=20.0)
    rec.add_argument("--seed", type=int, default=0)
    rec.add_argument("--encoder-noise", type=float, default=None, help="encoder noise rms [rad] (default encoder.toml's)")
    rec.add_argument("--out", required=True, help="folder for table.csv and encoder.csv")
    edge = sub.add_parser("edge", help="write the hand-made edge cases, one folder each")
    edge.add_argument("--out", required=True)
    for name in ("run", "compare", "qemu"):
        s = sub.add_parser(name)
        s.add_argument("table")
        s.add_argument("encoder")
        s.add_argument("--loop", action="store_true", help="restart the table at its end (the firmware's loop mode)")
        s.add_argument("--twin-inputs", action="store_true", help="give the Python port the twin's float64 values")
        if name == "run":
            s.add_argument("--out", required=True)
    args = parser.parse_args(argv)
    try:
        if args.cmd == "record":
            table, counts = record_counts(args.axis, args.profile, args.duration, args.seed, args.encoder_noise)
            out = Path(args.out)
            out.mkdir(parents=True, exist_ok=True)
            write_table_csv(out / "table.csv", table)
            write_counts_csv(out / "encoder.csv", counts)
            print(f"wrote {out / 'table.csv'} ({len(table)} steps) and {out / 'encoder.csv'} ({len(counts)} cycles)")
            return 0
        if args.cmd == "edge":
            for name, (table, counts, looped) in edge_cases().items():
                out = Path(args.out) / name
                out.mkdir(parents=True, exist_ok=True)
                write_table_csv(out / "table.csv", table)
                write_counts_csv(out / "encoder.csv", counts)
                print(f"wrote {out}/table.csv, encoder.csv" + ("  (replay with --loop)" if looped else ""))
            return 0
        table = read_column(Path(args.table), "angle_rad")
        counts = read_column(Path(args.encoder), "count").astype(np.int64)
        py = replay_python(table, counts, loop=args.loop, float32_inputs=not args.twin_inputs)
        if args.cmd == "run":
            write_result_csv(Path(args.out), py)
            print(f"wrote {args.out} ({len(py['cycle'])} cycles)")
            return 0
        c = replay_c(Path(args.table), Path(args.encoder), loop=args.loop)
        if args.cmd == "qemu":
            q = replay_qemu(table, counts, loop=args.loop)
            ins = q.pop("instructions")
            same = bit_identical(c, q)
            print(f"target build on QEMU vs host build: {'bit-identical' if same else 'DIFFERENT'} over {len(ins)} cycles")
            print(f"instructions per controller cycle (sc_step, call included): mean {ins.mean():.1f}, "
                  f"max {ins.max()}, min {ins.min()}")
            return 0 if same else 1
        r = compare(py, c)
        print(summary(r))
        return 0 if agree(r) else 1
    except InputError as e:
        print(f"firmware_replay: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
