"""Table III's irregular rows over the wave's phase draws, beside the paper's, and the figure.

    python tools/table3_phase_draws.py --out docs/table3_phase_draws.png [--draws 20] [--repeats 5]

On the shipped rig (motor.toml's friction and cogging), runs Table III's
irregular rows for phase draws 0 .. draws - 1 (each the ensemble average of
`repeats` runs, the encoder noise's seed varying, read as the rig logged it)
and the regular rows once, then the profiles alone on other spectra (their
roll / pitch rate ratios, 40 draws each). Prints in Markdown where the
paper's numbers stand among the draws and draws docs/table3_phase_draws.png
(docs/fidelity.md, "Why the twin's roll rows are milder").
"""

from __future__ import annotations

import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from twin import output  # noqa: E402
from twin.cli import Parser, run_main  # noqa: E402
from twin.rig import plant  # noqa: E402
from twin.validation import table3, table3_draws  # noqa: E402

# The spectra whose profiles are compared: the shipped one (waves.toml, peak at eq. 14's 0.9 rad/s), the other kind
# twin.run --spectrum offers, and JONSWAP peaks moved down to the ship model's resonances (0.50 roll, 0.55 pitch,
# Table II), where roll answers more than pitch.
SPECTRA = (("jonswap", 0.9), ("pierson-moskowitz", 0.9), ("jonswap", 0.7), ("jonswap", 0.6), ("jonswap", 0.55),
           ("jonswap", 0.5))
SPECTRUM_DRAWS = 40


def main(argv: list[str] | None = None) -> int:
    parser = Parser(prog="tools/table3_phase_draws.py", description=__doc__.splitlines()[0])
    parser.add_argument("--out", required=True, help="the figure (PNG)")
    parser.add_argument("--draws", type=int, default=20, help="phase draws (seeds 0 .. draws - 1)")
    parser.add_argument("--repeats", type=int, default=5, help="runs per draw's ensemble average")
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    args = parser.parse_args(argv)
    table3_draws.check_draws(args.draws, args.repeats)
    output.claim_file(args.out)  # before any work: a file of the user's there is refused

    motor = plant.load_motor()
    friction, cogging = motor.coulomb_friction_n_m, motor.cogging_amplitude_n_m
    start = time.monotonic()
    with ProcessPoolExecutor(max(1, args.workers)) as pool:
        rows = table3_draws.draw_rows(args.draws, args.repeats, friction, cogging, pool)
        reg = table3.ensemble_rows(friction, [("regular", "pitch"), ("regular", "roll")], args.repeats, pool,
                                   cogging_n_m=cogging)
    paper = table3.PAPER_TABLE_III
    print(f"friction {friction * 1e3:.2f} mN m, cogging {cogging * 1e3:.2f} mN m; {args.draws} phase draws, "
          f"{args.repeats} runs each ({time.monotonic() - start:.0f} s)\n")
    print("| row | metric | paper | twin, draw 0 | twin over the draws: min / median / max | draws below the paper's | "
          "draws within 15 % |")
    print("|---|---|---|---|---|---|---|")
    for axis in table3_draws.AXES:
        for m in table3.METRICS:
            values = [r[m] for r in rows[axis]]
            q = paper[("irregular", axis)][m]
            s = table3_draws.standing(values, q)
            print(f"| irregular {axis} | {m[:-4].upper()} | {q:.4f} | {values[0]:.4f} | {s['min']:.4f} / {s['median']:.4f} / "
                  f"{s['max']:.4f} | {s['below']:.0%} | {s['within']:.0%} |")
    per_draw = table3_draws.ratios(rows)
    regular = {"twin": {m: reg[("regular", "roll")][m] / reg[("regular", "pitch")][m] for m in table3.METRICS},
               "paper": {m: paper[("regular", "roll")][m] / paper[("regular", "pitch")][m] for m in table3.METRICS}}
    apart = table3_draws.cross_ratios(rows) if args.draws > 1 else None
    print("\n| roll / pitch | paper irregular | twin irregular, same phases: min / median / max | phases drawn apart: "
          "pairs at or above the paper's | paper regular | twin regular |")
    print("|---|---|---|---|---|---|")
    for m in table3.METRICS:
        v = np.array([d[m] for d in per_draw])
        q = paper[("irregular", "roll")][m] / paper[("irregular", "pitch")][m]
        above = "-" if apart is None else f"{np.mean(apart[m] >= q):.0%}"
        print(f"| {m[:-4].upper()} | {q:.2f} | {v.min():.2f} / {np.median(v):.2f} / {v.max():.2f} | {above} | "
              f"{regular['paper'][m]:.2f} | {regular['twin'][m]:.2f} |")

    spectra = []
    reg_p, reg_r = (table3_draws.profile_speeds(a, 0, "regular") for a in table3_draws.AXES)
    print(f"\nThe profiles alone, roll / pitch of the rate over {SPECTRUM_DRAWS} draws (5 % / median / 95 %); "
          f"regular (eq. 14): mean {reg_r[0] / reg_p[0]:.2f}, largest {reg_r[1] / reg_p[1]:.2f}\n")
    print("| spectrum | peak [rad/s] | mean abs rate | largest abs rate |")
    print("|---|---|---|---|")
    for kind, peak in SPECTRA:
        r = table3_draws.speed_ratios(kind, peak, SPECTRUM_DRAWS)
        spectra.append((f"{'JONSWAP' if kind == 'jonswap' else 'P-M'} {peak:g}", r))
        cells = [" / ".join(f"{x:.2f}" for x in np.percentile(r[:, j], [5, 50, 95])) for j in range(2)]
        print(f"| {kind}{' (shipped)' if (kind, peak) == SPECTRA[0] else ''} | {peak:g} | {cells[0]} | {cells[1]} |")

    from twin.viewing import plots

    fig = plots.phase_draws_figure(rows, paper, regular, spectra,
                                   f"Table III's irregular rows over {args.draws} phase draws on the shipped rig "
                                   f"(friction {friction * 1e3:.2f}, cogging {cogging * 1e3:.2f} mN m; {args.repeats} runs a draw)")
    plots.save(fig, args.out)
    print(f"\nwrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(run_main(main))
