"""Cycle budget of the firmware's 10 kHz control cycle, from the STM32 build's disassembly.

    python tools/firmware_budget.py firmware/build/stm32/twin.elf

`make -C firmware stm32` runs it. It disassembles the ELF (arm-none-eabi-objdump),
builds each function's control-flow graph, and takes the longest path through
it (callees included, loops at the bounds below), costing every instruction
with the Cortex-M4's published timings. The result is an estimate from the
code as compiled, not a measurement: the firmware also measures itself on the
board (DWT CYCCNT into isr_cycles_max / step_cycles_max, readable by a
debugger), which is the figure to trust once there is hardware.

Cost model (ARM Cortex-M4 TRM, DDI 0439B, Table 3-1 and, for the FPU, Table 7-1):
data processing 1, MLA/MLS 2, UDIV/SDIV up to 12, LDR/STR 2, LDRD/STRD 3,
PUSH/POP/LDM/STM 1 + registers, branches 1 + P with P = 3 (the worst pipeline
refill; every branch is costed as taken, so this over-counts), IT 1;
VADD/VSUB/VMUL/VABS/VNEG/VCMP/VMOV/VCVT/VMRS 1, VLDR/VSTR 2, VDIV/VSQRT 14,
VMLA/VMLS/VFMA 3, VPUSH/VPOP 1 + registers. Flash: 5 wait states at 168 MHz
(RM0090 Table 10), hidden by the ART accelerator's prefetch and 1 KB
instruction cache once the loop is warm (the whole cycle's code fits in it);
the pessimistic line adds 5 cycles for every 16-byte flash line the path's
functions span, as if each missed. Exception entry 12 and exit 10 cycles
(TRM 5.5.1), plus 17 for the lazily stacked FPU context (the handler uses
the FPU).
"""

from __future__ import annotations

import argparse
import math
import re
import subprocess
import sys
from dataclasses import dataclass, field

CPU_HZ = 168_000_000  # paper, section III
CONTROL_HZ = 10_000  # paper, section V
BUDGET = CPU_HZ // CONTROL_HZ  # 16,800 cycles per control period
P = 3  # pipeline refill, worst case (TRM: 1 to 3)
FLASH_WAIT_STATES = 5  # RM0090 Table 10, 150-168 MHz
EXCEPTION_OVERHEAD = 12 + 10 + 17  # entry, exit, lazy FP context

# Loop bounds per function (every loop in the function runs at most this many
# times); a function with a loop that is not listed is an error, so that no
# loop goes uncounted.
SPI_FRAME_CYCLES = 16 * CPU_HZ // (84_000_000 // 16)  # 16 bits at SCK = 84 MHz / 16: 512 cycles
LOOP_BOUNDS = {
    "sc_gains_at": math.ceil(math.log2(32 + 1)),  # bisection over SC_MAX_GAIN_POINTS = 32 speeds: 6
    "comm_duties": 3,  # three phases
    "pwm_set": 3,  # three phases
    "transfer": 1,  # SPI polling loops: their time is SPI_WAIT below
    "spin": 1,  # CSn delay loop: its time is in SPI_WAIT below
}
# Time spent waiting on hardware inside a function, per call, beyond its instructions.
SPI_WAIT = {"transfer": SPI_FRAME_CYCLES + 2 * 60}  # a 16-bit frame and the two 350 ns CSn delays

CONDS = "eq|ne|cs|hs|cc|lo|mi|pl|vs|vc|hi|ls|ge|lt|gt|le|al"
BRANCH = re.compile(rf"^b({CONDS})?(\.w|\.n)?$")


@dataclass
class Insn:
    addr: int
    mnem: str
    ops: str

    @property
    def base(self) -> str:
        """Mnemonic without width (.w/.n), data type (.f32) or IT condition suffix."""
        m = self.mnem.split(".")[0]
        if BRANCH.match(self.mnem) or m in ("bl", "blx", "bx", "cbz", "cbnz"):
            return m
        for c in CONDS.split("|"):
            if m.endswith(c) and len(m) > len(c) + 1 and m[: -len(c)] in KNOWN:
                return m[: -len(c)]
        return m


KNOWN = {"mov", "movs", "add", "adds", "sub", "subs", "vmov", "vneg", "vabs", "str", "ldr", "pop", "push", "bx",
         "and", "orr", "orrs", "eor", "cmp", "mvn", "vstr", "vldr", "strb", "ldrb", "strh", "ldrh", "lsl", "lsr"}


@dataclass
class Function:
    name: str
    insns: list[Insn] = field(default_factory=list)


def disassemble(elf: str, objdump: str) -> dict[str, Function]:
    text = subprocess.run([objdump, "-d", "--no-show-raw-insn", elf], capture_output=True, text=True, check=True).stdout
    funcs: dict[str, Function] = {}
    cur = None
    for line in text.splitlines():
        m = re.match(r"^([0-9a-f]+) <([^>]+)>:$", line)
        if m:
            cur = funcs.setdefault(m.group(2), Function(m.group(2)))
            continue
        m = re.match(r"^\s+([0-9a-f]+):\s+(\S+)\s*(.*)$", line)
        if m and cur is not None and not m.group(2).startswith("."):
            cur.insns.append(Insn(int(m.group(1), 16), m.group(2), m.group(3).split("@")[0].strip()))
    return funcs


def reg_count(ops: str) -> int:
    m = re.search(r"\{([^}]*)\}", ops)
    if not m:
        return 1
    n = 0
    for part in m.group(1).split(","):
        part = part.strip()
        r = re.match(r"^[rsd](\d+)-[rsd](\d+)$", part)
        n += int(r.group(2)) - int(r.group(1)) + 1 if r else 1
    return n


def cost(i: Insn) -> int:
    b = i.base
    if BRANCH.match(i.mnem) or b in ("bl", "blx", "bx", "cbz", "cbnz"):
        return 1 + P
    if b in ("udiv", "sdiv"):
        return 12
    if b in ("mla", "mls"):
        return 2
    if b in ("ldrd", "strd"):
        return 3
    if re.match(r"^(ldr|str)(b|h|sb|sh|ex)?$", b):
        return 2 + (P if b == "ldr" and i.ops.startswith("pc") else 0)
    if b in ("push", "pop", "ldm", "ldmia", "stm", "stmia", "stmdb"):
        return 1 + reg_count(i.ops) + (P if "pc" in i.ops else 0)
    if b in ("vdiv", "vsqrt"):
        return 14
    if b in ("vldr", "vstr"):
        return 2
    if b in ("vpush", "vpop", "vldmia", "vstmia", "vstmdb", "vldm", "vstm"):
        return 1 + reg_count(i.ops)
    if b in ("vmla", "vmls", "vfma", "vfms", "vnmla", "vnmls"):
        return 3
    return 1


def target(i: Insn) -> tuple[int | None, str | None]:
    m = re.match(r"^([0-9a-f]+)\s+<([^>+]+)(\+0x[0-9a-f]+)?>", i.ops.split(",")[-1].strip())
    return (int(m.group(1), 16), m.group(2)) if m else (None, None)


def conditional_exit(i: Insn) -> bool:
    """An exit under an IT condition (popeq {.., pc}, bxne lr): it may also fall through."""
    m = i.mnem.split(".")[0]
    for base in ("pop", "bx", "ldr", "ldmia", "ldm"):
        if m.startswith(base) and m[len(base):] in CONDS.split("|"):
            return True
    return False


def is_exit(i: Insn) -> bool:
    b = i.base
    return (b == "bx" and "lr" in i.ops) or (b in ("pop", "ldmia", "ldm") and "pc" in i.ops) or \
        (b == "ldr" and i.ops.startswith("pc"))


class Budget:
    def __init__(self, funcs: dict[str, Function]):
        self.funcs = funcs
        self.memo: dict[str, int] = {}
        self.loops: dict[str, int] = {}

    def function_cost(self, name: str) -> int:
        """Worst-path cycles of one call, callees included."""
        if name in self.memo:
            return self.memo[name]
        f = self.funcs[name]
        insns = f.insns
        addrs = [i.addr for i in insns]
        index = {a: k for k, a in enumerate(addrs)}
        lo, hi = addrs[0], addrs[-1]
        # Basic blocks: leaders at the entry, at branch targets inside, and after branches.
        leaders = {0}
        for k, i in enumerate(insns):
            b = i.base
            if BRANCH.match(i.mnem) or b in ("cbz", "cbnz") or is_exit(i):
                t, _ = target(i)
                if t is not None and lo <= t <= hi and t in index:
                    leaders.add(index[t])
                if k + 1 < len(insns):
                    leaders.add(k + 1)
            if b in ("tbb", "tbh"):
                raise SystemExit(f"firmware_budget: {name} has a jump table; costing it is not implemented")
        starts = sorted(leaders)
        blocks = []  # (first, last) indices
        for n, s in enumerate(starts):
            e = (starts[n + 1] if n + 1 < len(starts) else len(insns)) - 1
            blocks.append((s, e))
        block_of = {s: n for n, (s, _) in enumerate(blocks)}
        succ: list[list[int]] = [[] for _ in blocks]
        bcost = [0] * len(blocks)
        for n, (s, e) in enumerate(blocks):
            c = 0
            for i in insns[s : e + 1]:
                c += cost(i)
                if i.base in ("bl", "blx"):
                    _, callee = target(i)
                    if callee and callee in self.funcs and callee != name:
                        c += self.function_cost(callee)
            last = insns[e]
            b = last.base
            t, callee = target(last)
            falls = True
            if is_exit(last) and not conditional_exit(last):
                falls = False
            elif BRANCH.match(last.mnem) or b in ("cbz", "cbnz"):
                conditional = b in ("cbz", "cbnz") or last.mnem.split(".")[0] != "b"
                if t is not None and lo <= t <= hi and t in index:
                    succ[n].append(block_of[index[t]])
                elif callee and callee in self.funcs:  # tail call
                    c += self.function_cost(callee)
                falls = conditional
            if falls and e + 1 < len(insns):
                succ[n].append(n + 1)
            bcost[n] = c
        # Loops: strongly connected components, each costed bound x its blocks.
        comp = tarjan(len(blocks), succ)
        ncomp = max(comp) + 1
        members: list[list[int]] = [[] for _ in range(ncomp)]
        for n, cpt in enumerate(comp):
            members[cpt].append(n)
        ccost = [0] * ncomp
        csucc: list[set[int]] = [set() for _ in range(ncomp)]
        for cpt, ms in enumerate(members):
            looped = len(ms) > 1 or ms[0] in succ[ms[0]]
            bound = 1
            if looped:
                if name not in LOOP_BOUNDS:
                    raise SystemExit(f"firmware_budget: {name} has a loop (at 0x{insns[blocks[ms[0]][0]].addr:x}) "
                                     "with no bound in LOOP_BOUNDS")
                bound = LOOP_BOUNDS[name]
                self.loops[name] = bound
            ccost[cpt] = bound * sum(bcost[m] for m in ms)
            for m in ms:
                for s2 in succ[m]:
                    if comp[s2] != cpt:
                        csucc[cpt].add(comp[s2])
        # Longest path over the condensation, a DAG (Tarjan numbers it in reverse topological order).
        best = [0] * ncomp
        for cpt in range(ncomp):
            best[cpt] = ccost[cpt] + max((best[s2] for s2 in csucc[cpt]), default=0)
        total = best[comp[0]] + SPI_WAIT.get(name, 0)
        self.memo[name] = total
        return total

    def call_tree(self, name: str, seen=None) -> set[str]:
        seen = set() if seen is None else seen
        if name in seen or name not in self.funcs:
            return seen
        seen.add(name)
        for i in self.funcs[name].insns:
            if i.base in ("bl", "blx") or BRANCH.match(i.mnem):
                _, callee = target(i)
                if callee and callee != name:
                    self.call_tree(callee, seen)
        return seen

    def flash_lines(self, names: set[str]) -> int:
        lines = set()
        for n in names:
            for i in self.funcs[n].insns:
                lines.add(i.addr // 16)
        return len(lines)


def tarjan(n: int, succ: list[list[int]]) -> list[int]:
    """Strongly connected components; component numbers in reverse topological order."""
    index = [-1] * n
    low = [0] * n
    on = [False] * n
    stack: list[int] = []
    comp = [-1] * n
    counter = [0, 0]

    def visit(v: int) -> None:
        work = [(v, 0)]
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on[v] = True
        while work:
            u, k = work[-1]
            if k < len(succ[u]):
                work[-1] = (u, k + 1)
                w = succ[u][k]
                if index[w] < 0:
                    index[w] = low[w] = counter[0]
                    counter[0] += 1
                    stack.append(w)
                    on[w] = True
                    work.append((w, 0))
                elif on[w]:
                    low[u] = min(low[u], index[w])
            else:
                work.pop()
                if work:
                    low[work[-1][0]] = min(low[work[-1][0]], low[u])
                if low[u] == index[u]:
                    while True:
                        w = stack.pop()
                        on[w] = False
                        comp[w] = counter[1]
                        if w == u:
                            break
                    counter[1] += 1

    for v in range(n):
        if index[v] < 0:
            visit(v)
    return comp


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("elf")
    parser.add_argument("--objdump", default="arm-none-eabi-objdump")
    args = parser.parse_args(argv)
    funcs = disassemble(args.elf, args.objdump)
    b = Budget(funcs)
    step = b.function_cost("sc_step")
    step_tree = b.call_tree("sc_step")
    isr = b.function_cost("TIM6_DAC_IRQHandler")
    isr_tree = b.call_tree("TIM6_DAC_IRQHandler")
    spi = 2 * SPI_WAIT["transfer"]  # a normal read: two frames
    total = isr + EXCEPTION_OVERHEAD
    lines = b.flash_lines(isr_tree)
    print(f"== cycle budget: {CPU_HZ // 1_000_000} MHz / {CONTROL_HZ // 1000} kHz = {BUDGET} cycles per control period")
    print(f"{'function':<28}{'instructions':>13}{'worst path [cycles]':>21}")
    for n in sorted(isr_tree, key=lambda n: (n not in step_tree, n)):
        loop = f"  (loops x{b.loops[n]})" if n in b.loops else ""
        print(f"{n:<28}{len(funcs[n].insns):>13}{b.function_cost(n):>21}{loop}")
    n_step = sum(len(funcs[n].insns) for n in step_tree)
    print(f"controller cycle, sc_step and callees: {n_step} instructions, worst path {step} cycles "
          f"= {100 * step / BUDGET:.1f} % of {BUDGET}")
    print(f"control interrupt, TIM6_DAC_IRQHandler and callees: {sum(len(funcs[n].insns) for n in isr_tree)} "
          f"instructions; worst path {isr} cycles, of which up to {3 * SPI_WAIT['transfer']} waiting on the "
          f"AS5048A's SPI frames ({spi} in a read without error)")
    print(f"worst-case cycle estimate: {total} cycles of {BUDGET} ({100 * total / BUDGET:.1f} %), "
          f"exception entry/exit and FP context included")
    print(f"pessimistic, every one of the {lines} flash lines a cache miss: "
          f"{total + FLASH_WAIT_STATES * lines} cycles ({100 * (total + FLASH_WAIT_STATES * lines) / BUDGET:.1f} %)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
