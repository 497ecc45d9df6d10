"""Table III under each candidate reading, side by side, and the figure of the error over one wave cycle.

    python tools/table3_definitions.py --out docs/table3_definitions.png [--repeats 10] [--friction-mnm F] [--cogging-mnm C]

Runs each of the paper's four profiles `repeats` times on the shipped rig (or
at friction F and cogging C, as python -m twin.table3_fit does), computes MAE, MAXE and
RMSE under the eight readings of twin/validation/table3.py (true or encoder
angle; interpolated or held reference; the ensemble average's metrics or
the mean of each run's), prints them in Markdown beside the paper's with the
ratios MAXE/MAE and RMSE/MAE that do not depend on the friction's scale, and
draws regular pitch's error over one wave cycle (docs/fidelity.md, "Table
III's definition").
"""

from __future__ import annotations

import os
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from twin import output  # noqa: E402
from twin.cli import Parser, run_main  # noqa: E402
from twin.rig import plant  # noqa: E402
from twin.validation import table3  # noqa: E402

WINDOW_S = (6.0, 13.0)  # one cycle of the regular pitch motion (0.9 rad/s, eq. 14: 7.0 s), past the start


def main(argv: list[str] | None = None) -> int:
    p = Parser(prog="tools/table3_definitions.py", description=__doc__.splitlines()[0])
    p.add_argument("--out", required=True, help="the figure (PNG)")
    p.add_argument("--repeats", type=int, default=10)
    p.add_argument("--friction-mnm", type=float, default=None, help="Coulomb friction (default motor.toml's)")
    p.add_argument("--cogging-mnm", type=float, default=None, help="cogging amplitude (default motor.toml's)")
    p.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    a = p.parse_args(argv)
    output.claim_file(a.out)  # before any work: a file of the user's there is refused
    motor = plant.load_motor()
    friction = motor.coulomb_friction_n_m if a.friction_mnm is None else a.friction_mnm * 1e-3
    cogging = motor.cogging_amplitude_n_m if a.cogging_mnm is None else a.cogging_mnm * 1e-3
    with ProcessPoolExecutor(a.workers) as pool:
        runs = table3.ensemble_repeats(friction, table3.PROFILES, a.repeats, pool, cogging_n_m=cogging)
    print(f"friction {friction * 1e3:.2f} mN m, cogging {cogging * 1e3:.2f} mN m, {a.repeats} runs per profile\n")
    print("| profile | reading | MAE | MAXE | RMSE | MAXE/MAE | RMSE/MAE |")
    print("|---|---|---|---|---|---|---|")
    for key in table3.PROFILES:
        q = table3.PAPER_TABLE_III[key]
        print(f"| {key[1]} {key[0]} | **paper** | {q['mae_rad']:.4f} | {q['maxe_rad']:.4f} | {q['rmse_rad']:.4f} | "
              f"{q['maxe_rad'] / q['mae_rad']:.2f} | {q['rmse_rad'] / q['mae_rad']:.3f} |")
        for d in table3.CANDIDATES:
            m = table3.table_row(runs[key], d)
            mark = " (chosen)" if d == table3.TABLE_III else ""
            print(f"| | {d.name}{mark} | {m['mae_rad']:.4f} | {m['maxe_rad']:.4f} | {m['rmse_rad']:.4f} | "
                  f"{m['maxe_rad'] / m['mae_rad']:.2f} | {m['rmse_rad'] / m['mae_rad']:.3f} |")
    from twin.viewing import plots

    pairs = [(x, r) for x in ("angle_rad", "encoder_rad") for r in ("interpolated", "held")]
    fig = plots.definitions_figure(runs[("regular", "pitch")], pairs, WINDOW_S,
                                   f"Regular pitch, one wave cycle, friction {friction * 1e3:.2f}, cogging {cogging * 1e3:.2f} mN m: "
                                   "Table III's candidate readings")
    plots.save(fig, a.out)
    print(f"\nwrote {a.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(run_main(main))
