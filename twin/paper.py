"""`python -m twin.paper --out DIR`: the paper's figures and Table III, reproduced from the twin.

Figs. 4 and 5 (ship model), 7 (identification of the twin's own chirp),
8 and 9 (gain table, complementary sensitivity), 10 and 11 (tracking, the
ensemble average of 50 runs), 12 (IMU outputs) and Table III (MAE, MAXE,
RMSE of the ensemble average, with the paper's hardware figures beside the
twin's). DIR/README.md indexes them.

The 50 "repeated experiments" of Table III differ, on the twin, only in the
seed of the encoder's noise: the profile (and, for irregular waves, its
phases) is the same in all 50, as it was on the rig. The rig is the shipped
one: motor.toml's Coulomb friction (fitted to Table III's pitch rows by
`python -m twin.table3_fit`), its cogging and encoder.toml's noise (both
assumptions, docs/fidelity.md); `--encoder-noise-rad` sets another noise.
"""

from __future__ import annotations

import dataclasses
import os
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from twin.rig import metrics, tuning
from twin.csvread import read_columns
from twin.runfolder import csvio
from twin.cli import Parser, run_main
from twin.output import atomic_dir, claim_folder
from twin.rig.encoder import load_encoder
from twin.errors import InputError
from twin.validation.table3 import PAPER_TABLE_III, PROFILES

PAPER_BANDWIDTH_HZ = 100.0  # section V: "The bandwidth is around 100 Hz" (Fig. 9)


def _one_run(job: tuple) -> str:
    """One twin run of the ensemble, written as a run folder: (out, profile, axis, seed, imu, params)."""
    import twin

    out, profile_name, axis, seed, imu, params = job
    twin.simulate(profile_name, axis, seed, params=params, imu=imu).write(out)
    return out


def _trace(folder: Path) -> dict[str, np.ndarray]:
    return read_columns(folder / "trace.csv", ("time_s", "reference_rad", "angle_rad"))


def main(argv: list[str] | None = None) -> int:
    parser = Parser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", required=True, help="folder for the figures, tables and runs")
    parser.add_argument("--runs", type=int, default=50, help="ensemble size per profile (paper: 50)")
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    parser.add_argument("--encoder-noise-rad", type=float, default=None,
                        help="encoder noise rms for the ensemble (default: encoder.toml's)")
    args = parser.parse_args(argv)
    if args.runs < 1 or args.workers < 1:
        raise InputError("--runs and --workers must be at least 1")
    if args.encoder_noise_rad is None:
        args.encoder_noise_rad = load_encoder().noise_rms_rad
    if not (args.encoder_noise_rad >= 0 and np.isfinite(args.encoder_noise_rad)):
        raise InputError(f"--encoder-noise-rad must be a non-negative number, got {args.encoder_noise_rad}")
    from twin.sea import profile
    from twin.viewing import plots

    final = claim_folder(args.out)  # before any work: a folder of the user's is refused, not replaced
    with atomic_dir(final) as out:  # the figures, the tables and the runs, renamed into place once all are made
        wall_s = _reproduce(args, final, out, plots, profile)
    print(f"wrote {final} (README.md, table_iii.json, the figures and runs/) in {wall_s:.0f} s")
    return 0


def _reproduce(args, final: Path, out: Path, plots, profile) -> float:
    """main's work, written into `out` (the temporary folder that becomes `final`); returns its wall seconds."""
    t0 = time.perf_counter()
    written = []

    def save(fig, name):
        plots.save(fig, out / name)
        written.append(name)
        print(f"made {final / name}")

    # Figs. 4 and 5: the ship model.
    for wave, name in (("regular", "fig4_regular.png"), ("irregular", "fig5_irregular.png")):
        both = {axis: profile.model_profile(axis, wave, 20.0, 0) for axis in ("pitch", "roll")}
        save(plots.ship_motion_figure(both, wave), name)
    # Figs. 8 and 9: the gain table.
    from twin.rig.controller import load_schedule

    table = tuning.design_table(load_schedule())
    save(plots.gain_table_figure(table), "fig8_gains.png")
    save(plots.complementary_figure(table), "fig9_complementary.png")
    bandwidths = {v: tuning.bandwidth_hz(float(np.interp(v, table["speeds_rad_s"], table["kp_per_rad"])), float(np.interp(v, table["speeds_rad_s"], table["ki_per_rad_s"]))) for v in (0.05, 7.5, 15.0)}

    runs_dir = out / "runs"
    from twin.sim.rigparams import load_params

    shipped = load_params()
    noisy = dataclasses.replace(shipped, encoder=dataclasses.replace(shipped.encoder, noise_rms_rad=args.encoder_noise_rad))
    with tempfile.TemporaryDirectory() as tmp:
        jobs = [(str(runs_dir / "chirp_pitch"), "chirp", "pitch", 0, None, shipped)]
        for wave, axis in PROFILES:
            jobs.append((str(runs_dir / f"{wave}_{axis}_imu"), wave, axis, 0, "default", shipped))
            # The same table in every repeat (the irregular phases of seed 0), as on the rig:
            # the run seed then varies only the encoder noise.
            table = Path(tmp) / f"{wave}_{axis}.csv"
            csvio.write_profile(table, profile.model_profile(axis, wave, 20.0, 0))
            for seed in range(args.runs):
                jobs.append((str(runs_dir / f"{wave}_{axis}" / f"seed{seed:02d}"), str(table), axis, seed, None, noisy))
        print(f"running {len(jobs)} twin runs on {args.workers} worker(s) ...", flush=True)
        with ProcessPoolExecutor(max_workers=args.workers) as pool:
            for k, _ in enumerate(pool.map(_one_run, jobs, chunksize=4), 1):
                if k % 20 == 0 or k == len(jobs):
                    print(f"  {k}/{len(jobs)} runs ({time.perf_counter() - t0:.0f} s)", flush=True)

    # Fig. 7: identification of the twin's chirp.
    from twin.validation import identify

    fit = identify.fit_second_order(identify.load_trace(runs_dir / "chirp_pitch" / "trace.csv"))
    cmp7 = identify.compare(fit.model)
    identify.plot_fig7(fit, out / "fig7_identification.png", title="Motor identification of the twin's open-loop chirp")
    written.append("fig7_identification.png")

    # Figs. 10, 11 and Table III: the ensemble average of the runs.
    rows, panels = {}, {}
    for wave, axis in PROFILES:
        traces = [_trace(runs_dir / f"{wave}_{axis}" / f"seed{s:02d}") for s in range(args.runs)]
        n = min(len(t["time_s"]) for t in traces)  # a run that slipped is longer
        mean_angle = np.mean([t["angle_rad"][:n] for t in traces], axis=0)
        ref = traces[0]["reference_rad"][:n]
        ensemble = metrics.tracking(mean_angle - ref)
        per_run = [metrics.tracking(t["angle_rad"][:n] - ref) for t in traces]
        rows[(wave, axis)] = {"ensemble": ensemble, "per_run_mean": {k: float(np.mean([m[k] for m in per_run])) for k in ensemble}}
        panels.setdefault(wave, []).append({"label": f"{axis}, {wave}: ensemble of {args.runs}, MAXE {ensemble['maxe_rad']:.4f} rad",
                                            "time_s": traces[0]["time_s"][:n], "reference_rad": ref, "angle_rad": mean_angle})  # fmt: skip
    save(plots.tracking_figure(panels["regular"], "Tracking, regular wave inputs (paper Fig. 10; twin ensemble average)"), "fig10_tracking_regular.png")
    save(plots.tracking_figure(panels["irregular"], "Tracking, irregular wave inputs (paper Fig. 11; twin ensemble average)"), "fig11_tracking_irregular.png")

    # Fig. 12: the IMU outputs.
    from twin.plot_imu import load_imu_run

    save(plots.imu_figure([load_imu_run(str(runs_dir / f"{w}_{a}_imu")) for w, a in PROFILES], "MAX21100 outputs (paper Fig. 12; twin)"), "fig12_imu.png")

    # Table III, the twin beside the paper.
    lines = [
        "| profile | MAE twin | MAE paper | MAXE twin | MAXE paper | RMSE twin | RMSE paper | MAE twin, single runs |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for key in PROFILES:
        e, p, s = rows[key]["ensemble"], PAPER_TABLE_III[key], rows[key]["per_run_mean"]
        lines.append(f"| {key[1]} {key[0]} | {e['mae_rad']:.4f} | {p['mae_rad']:.4f} | {e['maxe_rad']:.4f} | {p['maxe_rad']:.4f} | "
                     f"{e['rmse_rad']:.4f} | {p['rmse_rad']:.4f} | {s['mae_rad']:.4f} |")  # fmt: skip
    table_md = "\n".join(lines)
    print("\nTable III (rad): twin ensemble average of", args.runs, "runs beside the paper's hardware")
    print(table_md)
    print(f"\nFig. 7: fit of the twin's chirp against eq. (16): magnitude within {np.max(np.abs(cmp7.magnitude_error_pct)):.2f} %, "
          f"phase within {np.max(np.abs(cmp7.phase_error_deg)):.2f} deg, DC gain {cmp7.dc_gain_error_pct:+.2f} %")
    print("Fig. 9: closed-loop bandwidth " + ", ".join(f"{bw:.0f} Hz at {v:g} rad/s" for v, bw in bandwidths.items())
          + f" (paper: about {PAPER_BANDWIDTH_HZ:.0f} Hz)")
    result = {
        "runs_per_profile": args.runs,
        "encoder_noise_rad": args.encoder_noise_rad,
        "table_iii": {f"{w}_{a}": {"twin": rows[(w, a)], "paper": PAPER_TABLE_III[(w, a)]} for w, a in PROFILES},
        "fig7_vs_eq16": cmp7.as_dict(),
        "fig9_bandwidth_hz": {str(v): bw for v, bw in bandwidths.items()},
        "wall_s": time.perf_counter() - t0,
    }
    csvio.write_json(out / "table_iii.json", result)
    readme = ["# The paper reproduced by the twin", "", f"Made by `python -m twin.paper --out {args.out}` in {result['wall_s']:.0f} s.", "",
              f"## Table III (rad): ensemble average of {args.runs} twin runs per profile, encoder noise {args.encoder_noise_rad:g} rad rms", "",
              table_md, "", "## Figures", ""] + [f"- [{n}]({n})" for n in written]  # fmt: skip
    (out / "README.md").write_text("\n".join(readme) + "\n")
    return result["wall_s"]


if __name__ == "__main__":
    raise SystemExit(run_main(main))
