"""`python -m twin.compare`: hold one run against another (hardware against twin), with a verdict.

    python -m twin.compare HW_RUN TWIN_RUN                    # -> runs/compare_HW_vs_TWIN/
    python -m twin.compare HW_RUN TWIN_RUN --out cmp --rrd cmp/pair.rrd
    python -m twin.compare RUN_A RUN_B --tolerances my_compare.toml

Puts the first run (A) on the second's (B) clock, by the runs' time bases
(twin/runfolder/runs.py): two runs on the controller's cycle clock (twin runs, captures)
share it, offset 0 and drift 0 ("shared cycle clock"); otherwise the time
offset comes from the cross-correlation of the rotor angles (sub-sample) and
the clock drift from the offsets in windows ("signal cross-correlation"),
unbiased only against a twin of the same physics: calibrate first.
--align signal|cycle forces one. The cross-correlation is reported either
way as a physics diagnostic (how much A lags B, how fast A's schedule falls
behind), with each run's schedule slip and a capture's clock facts (device
clock vs host, tick-counter jumps repaired). Then writes to --out:

    report.md       the figures below and every number, with the verdict
    metrics.json    the same numbers, machine-readable (with the spectra and Allan curves)
    tracking.png    reference, angle and error of each run (the paper's Figs. 10-11)
    imu.png         gyro and accelerometer of each run (Fig. 12)
    spectra.png     Welch power spectra of the six IMU axes, both runs
    allan.png       overlapping Allan deviations of the six IMU axes, both runs

Any two run folders work, twin or hardware (a hardware run's tracking error
is its encoder angle minus the reference). The numerics are
twin/validation/alignment.py and twin/validation/comparison.py; the tolerances
assets/params/compare.toml.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from twin.runfolder import csvio, rundata, runs
from twin.validation import alignment, comparison
from twin import view as viewer
from twin.cli import Parser
from twin.output import atomic_dir, claim_folder
from twin.errors import InputError



def parse_args(argv):
    p = Parser(description=__doc__.splitlines()[0])
    p.add_argument("run_a", metavar="HW_RUN", help="the run judged (hardware, or any run folder)")
    p.add_argument("run_b", metavar="TWIN_RUN", help="the reference run (twin, or any run folder)")
    p.add_argument("--out", default=None, help="output folder (default runs/compare_A_vs_B)")
    p.add_argument("--tolerances", default=None, help="verdict TOML (default assets/params/compare.toml)")
    p.add_argument("--rate-hz", type=float, default=alignment.DEFAULT_RATE_HZ, help="alignment grid rate (default 1000)")
    p.add_argument("--window-s", type=float, default=alignment.DEFAULT_WINDOW_S, help="drift window length (default 4 s)")
    p.add_argument("--max-lag-s", type=float, default=alignment.DEFAULT_MAX_LAG_S, help="largest offset searched (default 0.25 s)")
    p.add_argument("--align", choices=comparison.ALIGN_MODES, default="auto",
                   help="auto (default): shared cycle clock when both runs are on it, else signal cross-correlation; "
                        "signal or cycle forces one")
    viewer.add_viewer_args(p)
    return p.parse_args(argv)


def label_of(run: rundata.RunData, role: str) -> str:
    """'A: hardware (SYNTHETIC)' etc.: a synthetic fixture is never shown as a real log."""
    return f"{role}: {run.source}" + (" (SYNTHETIC)" if run.meta.get("synthetic") else "")


def compare(run_a: str | Path, run_b: str | Path, tolerances: str | Path | None = None,
            rate_hz: float = alignment.DEFAULT_RATE_HZ, window_s: float = alignment.DEFAULT_WINDOW_S,
            max_lag_s: float = alignment.DEFAULT_MAX_LAG_S,
            align: str = "auto") -> tuple[rundata.RunData, rundata.RunData, alignment.Alignment, dict]:
    """Read, check, align and compare two run folders (no files written).

    align: 'auto' (by the time bases, twin/validation/comparison.py's alignment_method), 'signal' or 'cycle'.

    Returns
    -------
    (RunData, RunData, Alignment, dict)
        Both runs, A's alignment on B, and the figures of
        :func:`twin.validation.comparison.compare_runs`.

    Raises
    ------
    InputError
        Not run folders, different axes or profiles, nothing to align on, no overlap.
    """
    tol = comparison.load_tolerances(tolerances)
    a, b = rundata.read_run(run_a), rundata.read_run(run_b)
    comparison.check_comparable(a, b)
    src = comparison.tracking_source(a, b)
    ta, ya = comparison.alignment_signal(a, src)
    tb, yb = comparison.alignment_signal(b, src)
    method = comparison.alignment_method(a, b, align)
    # The cross-correlation always: the clock fit (signal), or the physics diagnostic (cycle).
    fit = alignment.align(ta, ya, tb, yb, rate_hz=rate_hz, window_s=window_s, max_lag_s=max_lag_s)
    al = fit if method == alignment.METHOD_SIGNAL else alignment.shared_clock(ta, tb)
    result = comparison.compare_runs(a, b, al, tol)
    result["time_base"] = {"a": runs.time_base(a.meta), "b": runs.time_base(b.meta)}
    result["physics"] = comparison.physics_diagnostic(fit, method, tol)
    result["slip"] = {"a": comparison.schedule_slip(a), "b": comparison.schedule_slip(b)}
    result["clock_facts"] = {"a": comparison.capture_clock(a), "b": comparison.capture_clock(b)}
    if result["angle_residual_rad"]["samples"] == 0:
        raise InputError(f"{a.path} and {b.path} do not overlap once aligned")
    result["runs"] = {"a": {"path": str(a.path), "label": label_of(a, "A"), "source": a.source, "synthetic": a.meta.get("synthetic")},
                      "b": {"path": str(b.path), "label": label_of(b, "B"), "source": b.source, "synthetic": b.meta.get("synthetic")}}
    result["axis"], result["profile"] = a.axis, a.meta.get("profile")
    return a, b, al, result


# ---- figures -----------------------------------------------------------------------------


def _figures(out: Path, a: rundata.RunData, b: rundata.RunData, al: alignment.Alignment, result: dict) -> list[str]:
    from twin.viewing import plots  # matplotlib only here

    src = result["tracking_error_source"].split()[0]
    names = []
    pairs = [(a, al.to_b_clock_s, result["runs"]["a"]["label"]), (b, np.asarray, result["runs"]["b"]["label"])]
    track = [{"label": lab, "time_s": clock(r.trace["time_s"]), "reference_rad": r.trace["reference_rad"], "angle_rad": r.trace[src]}
             for r, clock, lab in pairs]
    if all(np.isfinite(t["reference_rad"]).any() for t in track):
        plots.save(plots.tracking_figure(track, f"Tracking ({src} vs reference), {a.axis} {result['profile']}"), out / "tracking.png")
        names.append("tracking.png")
    if a.imu is not None and b.imu is not None:
        imu_runs = []
        for r, clock, lab in pairs:
            dps = ((r.meta.get("params") or {}).get("imu") or {}).get("gyro_range_dps", 250)
            imu_runs.append({"label": lab, "axis": r.axis, "time_s": clock(r.imu.time_s), "gyro_rad_s": r.imu.gyro_rad_s,
                             "accel_m_s2": r.imu.accel_m_s2, "gyro_limit_rad_s": math.radians(float(dps))})
        plots.save(plots.imu_figure(imu_runs, f"IMU outputs, {a.axis} {result['profile']}"), out / "imu.png")
        plots.save(_channel_figure(result, "spectra"), out / "spectra.png")
        plots.save(_channel_figure(result, "allan"), out / "allan.png")
        names += ["imu.png", "spectra.png", "allan.png"]
    return names


def _channel_figure(result: dict, kind: str):
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 3, figsize=(13, 7), squeeze=False)
    units = ["rad/s"] * 3 + ["m/s$^2$"] * 3
    for key in ("a", "b"):
        lab = result["runs"][key]["label"]
        if kind == "spectra":
            x, ys = result["spectra"][key]["freq_hz"][1:], result["spectra"][key]["psd"][1:]
        else:
            x, ys = result["allan"][key]["tau_s"], result["allan"][key]["adev"]
        for c, ax in enumerate(axes.flat):
            ax.loglog(x, ys[:, c], lw=0.9, label=lab)
    for c, ax in enumerate(axes.flat):
        ax.set_title(comparison.IMU_AXES[c])
        ax.grid(True, which="both", alpha=0.3)
        if kind == "spectra":
            ax.set_xlabel("frequency [Hz]")
            ax.set_ylabel(f"PSD [({units[c]})$^2$/Hz]")
        else:
            ax.set_xlabel("tau [s]")
            ax.set_ylabel(f"Allan deviation [{units[c]}]")
    axes[0, 0].legend(fontsize=8)
    fig.suptitle("Welch power spectra" if kind == "spectra" else "Overlapping Allan deviation")
    fig.tight_layout()
    return fig


# ---- report --------------------------------------------------------------------------------


def _f(v, fmt: str = ".4g") -> str:
    return "n/a" if v is None or (isinstance(v, float) and not math.isfinite(v)) else format(v, fmt)


def report_md(result: dict, figures: list[str]) -> str:
    """The Markdown report of a comparison result."""
    ra, rb = result["runs"]["a"], result["runs"]["b"]
    al = result["alignment"]
    lines = [f"# Comparison: {ra['label']} vs {rb['label']}", "",
             f"- A: `{ra['path']}`", f"- B: `{rb['path']}`", f"- axis {result['axis']}, profile {result['profile']}", ""]
    if ra["synthetic"] or rb["synthetic"]:
        lines += ["**SYNTHETIC data**: at least one run is a synthetic fixture made from a twin run "
                  "(twin/validation/synthetic.py), not a real hardware log.", ""]
    v = result["verdict"]
    lines += [f"## Verdict: {'PASS' if v['passed'] else 'FAIL'}", "", "| check | value | limit | |", "|---|---|---|---|"]
    lines += [f"| {n} | {_f(c['value'])} | {_f(c['limit'])} | {'pass' if c['passed'] else '**fail**'} |" for n, c in v["checks"].items()]
    tbase = result.get("time_base") or {}
    lines += ["", "## Alignment (A onto B's clock)", "",
              f"- method: {al.get('method', alignment.METHOD_SIGNAL)} (time bases: A {tbase.get('a', '?')}, B {tbase.get('b', '?')})",
              f"- time offset: {al['offset_s'] * 1e3:.4f} ms (A lags B; whole-record cross-correlation {al['whole_record_offset_s'] * 1e3:.4f} ms)",
              f"- clock drift: {al['drift_ppm']:.3f} ppm (A's clock fast), from {len(al['windows'])} windows",
              f"- overlap: {al['overlap_s']:.3f} s"] + ([f"- note: {al['note']}"] if al["note"] else [])
    if al.get("method", alignment.METHOD_SIGNAL) == alignment.METHOD_SIGNAL:
        lines.append("- the signal cross-correlation is unbiased only against a twin of the same physics: "
                     "calibrate first (python -m twin.calibrate), then compare again with the calibrated twin")
    lines += [""] + _physics_lines(result)
    lines += ["## Tracking (Table III form)", "", f"error = {result['tracking_error_source']}", "",
              "| run | MAE [rad] | MAXE [rad] | RMSE [rad] |", "|---|---|---|---|"]
    for key, r in (("a", ra), ("b", rb)):
        m = result["tracking"][key]
        lines.append(f"| {r['label']} | " + (" | ".join(_f(m[k]) for k in ("mae_rad", "maxe_rad", "rmse_rad")) if m else "n/a | n/a | n/a") + " |")
    ar = result["angle_residual_rad"]
    lines += ["", f"Rotor angle residual A - B: mean {_f(ar['mean'])}, RMS {_f(ar['rms'])}, max {_f(ar['max'])} rad ({ar['samples']} samples)", ""]
    if result["imu_residuals"]:
        lines += ["## IMU residuals A - B (A resampled onto B's samples)", "",
                  "| axis | mean | RMS | max |abs| | noise density A | noise density B | ratio |", "|---|---|---|---|---|---|---|"]
        for n, s in result["imu_residuals"].items():
            d = result["noise_density"][n]
            lines.append(f"| {n} | {_f(s['mean'])} | {_f(s['rms'])} | {_f(s['max'])} | {_f(d['a'])} | {_f(d['b'])} | {_f(d['ratio'], '.3f')} |")
        lines += ["", "Units: gyro rad/s, accel m/s^2; noise densities per sqrt(Hz), the white-noise line of "
                  "each Allan curve at tau = 1 s (meaningful on static runs; under motion it includes the motion).", ""]
    else:
        lines += ["No IMU comparison: at least one run has no mav0/imu0/data.csv.", ""]
    if figures:
        lines += ["## Figures", ""] + [f"![{n}]({n})" for n in figures] + [""]
    return "\n".join(lines)


def _physics_lines(result: dict) -> list[str]:
    """The physics diagnostic, the schedule slips and a capture's clock facts, for report.md."""
    ph = result.get("physics")
    if ph is None:
        return []
    lines = ["## Physics diagnostic (cross-correlation of the rotor angles)", "",
             f"- {ph['summary']} (whole record {ph['whole_record_lag_s'] * 1e3:.3f} ms, {ph['windows']} windows)",
             f"- {ph['note']}"]
    for key in ("a", "b"):
        s = result["slip"][key]
        lab = result["runs"][key]["label"]
        if s is None:
            lines.append(f"- schedule slip of {lab}: n/a (no step changes)")
            continue
        extra = f"; meta.json: {s['meta_slip_cycles']} cycles" if s["meta_slip_cycles"] is not None else ""
        lines.append(f"- schedule slip of {lab}: {s['slip_s'] * 1e3:.1f} ms (step {s['last_step']} began at "
                     f"{s['last_step_start_s']:.3f} s, nominal {s['nominal_start_s']:.3f} s{extra})")
    for key in ("a", "b"):
        c = result["clock_facts"][key]
        if c is None:
            continue
        lab = result["runs"][key]["label"]
        drift = "n/a" if c["device_vs_host_drift_ppm"] is None else f"{c['device_vs_host_drift_ppm']:+.1f} ppm"
        jumps = ", ".join(f"{_f(j['jump_s'] * 1e3 if j['jump_s'] is not None else None, '+.3f')} ms at {_f(j['time_s'], '.3f')} s"
                          for j in c["tick_jumps_listed"])
        lines.append(f"- capture clock of {lab}: device clock vs host {drift}; tick-counter jumps repaired: "
                     f"{c['tick_jumps']}" + (f" ({jumps})" if jumps else ""))
    return lines + [""]


def write_outputs(out: Path, a, b, al, result: dict) -> None:
    """report.md, metrics.json and the PNGs, written atomically as one folder."""
    with atomic_dir(out) as tmp:
        figures = _figures(tmp, a, b, al, result)
        csvio.write_json(tmp / "metrics.json", result)
        (tmp / "report.md").write_text(report_md(result, figures))


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    viewer.check_viewer_args(args)
    for name in ("rate_hz", "window_s", "max_lag_s"):
        if not (math.isfinite(getattr(args, name)) and getattr(args, name) > 0):
            raise InputError(f"--{name.replace('_', '-')} must be a positive number")
    out = Path(args.out) if args.out else Path("runs") / f"compare_{Path(args.run_a).name}_vs_{Path(args.run_b).name}"
    claim_folder(out, inputs=(args.run_a, args.run_b))
    a, b, al, result = compare(args.run_a, args.run_b, args.tolerances, args.rate_hz, args.window_s, args.max_lag_s, args.align)
    write_outputs(out, a, b, al, result)
    print(f"alignment: {al.method}; offset {al.offset_s * 1e3:.4f} ms, drift {al.drift_ppm:.3f} ppm (A onto B)")
    if al.method == alignment.METHOD_SIGNAL:
        print("  (unbiased only against a twin of the same physics: calibrate first)")
    print(f"physics: {result['physics']['summary']}")
    print(f"  {result['physics']['note']}")
    for key in ("a", "b"):
        s, c = result["slip"][key], result["clock_facts"][key]
        if s is not None:
            print(f"{result['runs'][key]['label']}: schedule slip {s['slip_s'] * 1e3:.1f} ms")
        if c is not None:
            drift = "n/a" if c["device_vs_host_drift_ppm"] is None else f"{c['device_vs_host_drift_ppm']:+.1f} ppm"
            sizes = ", ".join(f"{j['jump_s'] * 1e3:+.3f} ms" for j in c["tick_jumps_listed"] if j["jump_s"] is not None)
            print(f"{result['runs'][key]['label']}: device clock vs host {drift}; tick jumps repaired {c['tick_jumps']}"
                  + (f" ({sizes})" if sizes else ""))
    for key in ("a", "b"):
        m = result["tracking"][key]
        if m:
            print(f"{result['runs'][key]['label']}: MAE {m['mae_rad']:.4f}  MAXE {m['maxe_rad']:.4f}  RMSE {m['rmse_rad']:.4f}  (rad)")
    failed = [n for n, c in result["verdict"]["checks"].items() if not c["passed"]]
    print(f"verdict: {'PASS' if not failed else 'FAIL (' + ', '.join(failed) + ')'}")
    print(f"wrote {out}/report.md, metrics.json")
    if viewer.wants_viewer(args):
        # The recording shifts A by the offset; the drift (< 1 ms over a run) is not applied to it.
        viewer.record([a.path, b.path], args, offsets_s=[-al.offset_s, 0.0])
    return 0


if __name__ == "__main__":
    from twin.cli import run_main

    raise SystemExit(run_main(main))
