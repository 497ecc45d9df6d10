"""The rig's friction and cogging from the paper's Table III: fitted on the pitch rows, the roll rows predicted.

No datasheet gives the GBM5108's Coulomb friction or cogging, yet they are
what most separates the twin's ideal plant from the paper's hardware (Table
III: the frictionless twin's errors are about 60 % of the rig's). Table III
is an ensemble average of 50 repeated runs of each profile. This module runs
that ensemble on the twin (the same profile each time, the encoder noise's
seed varying, as twin.paper does) for a given friction and cogging, and fits
the pair of a grid that brings the twin's two pitch rows (MAE, MAXE, RMSE of
regular and irregular waves) closest to the paper's, in the least squares of
the log ratios (every metric counts alike whatever its size). The roll rows
are not used by the fit: the twin's roll rows at the fitted pair are its
prediction of them. The pitch rows fix friction + about half the cogging
well and the split between them poorly (docs/fidelity.md, "Table III as a
measurement of the rig's friction"). The numerics and the fit's README.md
and table3_fit.json; `python -m twin.table3_fit` is the command.
"""

from __future__ import annotations

import dataclasses
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from twin.errors import InputError
from twin.rig import metrics
from twin.runfolder import csvio
from twin.validation.robustness import Case, Disturbance, closed_loop

# Table III of the paper: hardware, ensemble average of 50 runs, rad.
PAPER_TABLE_III = {
    ("regular", "pitch"): {"mae_rad": 0.0036, "maxe_rad": 0.0110, "rmse_rad": 0.0042},
    ("regular", "roll"): {"mae_rad": 0.0029, "maxe_rad": 0.0091, "rmse_rad": 0.0034},
    ("irregular", "pitch"): {"mae_rad": 0.0038, "maxe_rad": 0.0112, "rmse_rad": 0.0044},
    ("irregular", "roll"): {"mae_rad": 0.0037, "maxe_rad": 0.0118, "rmse_rad": 0.0043},
}
PROFILES = [("regular", "pitch"), ("regular", "roll"), ("irregular", "pitch"), ("irregular", "roll")]
FIT_ROWS = [("regular", "pitch"), ("irregular", "pitch")]
METRICS = ("mae_rad", "maxe_rad", "rmse_rad")
# The rig's encoder noise while its friction and cogging are fitted. Table III
# cannot fix it (its ensemble average averages the noise out). An assumption
# (docs/fidelity.md): 0.5 mrad rms, half the AS5048A datasheet's 0.06 deg bound
# (a reading jittering over its last 3 bits, as users report, is 8 counts peak
# to peak, 1.3 counts rms at 6 sigma).
ENCODER_NOISE_RAD = 5.0e-4
# The cogging where only the friction is fitted (one --cogging-mnm): 0.5 mN m, 0.1 % of
# the 0.44 N m stall torque (no figure published for a gimbal motor; 24N22P cogs at
# the high lcm 264, a low-cogging design).
COGGING_N_M = 5.0e-4
TRACE_EVERY = 10  # the trace's 1 kHz rows, what twin.run's trace.csv and a rig's logger hold


@dataclasses.dataclass(frozen=True)
class Definition:
    """One reading of Table III: which angle, against which reference, and how the 50 runs are combined.

    angle: "angle_rad" (the true rotor angle, which only the twin knows) or
    "encoder_rad" (the AS5048A's reading, all the rig had); reference:
    "interpolated" (the profile between its 10 ms rows) or "held" (the table
    row in force on the table's clock, the staircase a logger of the table
    records); ensemble: True for the metrics of the runs' average angle (the
    paper: "the ensemble average of 50 repeated experiments"), False for the
    average of each run's metrics.
    """

    angle: str
    reference: str
    ensemble: bool = True

    @property
    def name(self) -> str:
        return f"{'true' if self.angle == 'angle_rad' else 'encoder'} vs {self.reference}, " + (
            "ensemble average" if self.ensemble else "mean of the runs")


CANDIDATES = tuple(Definition(a, r, e) for a in ("angle_rad", "encoder_rad") for r in ("interpolated", "held") for e in (True, False))
# The definition Table III is read in (docs/fidelity.md, "Table III's definition"): an assumption, the one the rig
# could measure (its encoder against the table it ran) and whose shape the paper's numbers have.
TABLE_III = Definition("encoder_rad", "held", ensemble=True)
# The twin's own reading (meta.json's "tracking"), under which the shipped motor.toml's friction was fitted.
TWIN_READING = Definition("angle_rad", "interpolated", ensemble=True)
READINGS = {"as-logged": TABLE_III, "true-interpolated": TWIN_READING}  # python -m twin.table3_fit --reading


def run_repeat(job) -> dict[str, np.ndarray]:
    """One repeat's trace rows: time, true and encoder angle, the interpolated and the held reference.

    The same table (seed 0's, or the job's sixth item's) in every repeat, as on the rig; only the encoder's stream
    (from `seed`) varies.
    """
    from twin.sea.profile import TABLE_STEP_S, build_profile

    wave, axis, seed, friction_n_m, cogging_n_m, *draw = job
    table_seed = draw[0] if draw else 0  # the irregular table's phase draw (twin.validation.table3_draws varies it)
    d = Disturbance(friction_n_m, cogging_n_m, 0.0, ENCODER_NOISE_RAD)
    trace, _ = closed_loop(Case(axis, wave, table_seed), d, encoder_seed=seed, trace_every=TRACE_EVERY)
    prof = build_profile(wave, axis, None, table_seed)
    t = trace.column("time_s")
    return {"time_s": t, "angle_rad": trace.column("angle_rad"), "encoder_rad": trace.column("encoder_rad"),
            "interpolated": np.interp(t, prof.time_s, prof.angle_rad),
            "held": metrics.held_reference(t, prof.time_s, prof.angle_rad, TABLE_STEP_S)}


def table_row(repeats: list[dict[str, np.ndarray]], definition: Definition = TABLE_III) -> dict[str, float]:
    """MAE, MAXE, RMSE of one profile's repeats under a definition, over the shortest repeat (a run that slipped is longer)."""
    n = min(len(r["time_s"]) for r in repeats)
    reference = repeats[0][definition.reference][:n]
    if definition.ensemble:
        return metrics.tracking(np.mean([r[definition.angle][:n] for r in repeats], axis=0) - reference)
    each = [metrics.tracking(r[definition.angle][:n] - reference) for r in repeats]
    return {k: float(np.mean([m[k] for m in each])) for k in each[0]}


def ensemble_repeats(friction_n_m: float, profiles=PROFILES, repeats: int = 10, pool: ProcessPoolExecutor | None = None,
                     cogging_n_m: float = COGGING_N_M) -> dict[tuple[str, str], list[dict[str, np.ndarray]]]:
    """Each profile's `repeats` runs at this friction and cogging (the encoder noise's seed varying), their trace rows."""
    jobs = [(w, a, s, friction_n_m, cogging_n_m) for w, a in profiles for s in range(repeats)]
    runs = list(pool.map(run_repeat, jobs) if pool is not None else map(run_repeat, jobs))
    return {key: runs[k * repeats:(k + 1) * repeats] for k, key in enumerate(profiles)}


def ensemble_rows(friction_n_m: float, profiles=PROFILES, repeats: int = 10, pool: ProcessPoolExecutor | None = None,
                  definition: Definition = TABLE_III, cogging_n_m: float = COGGING_N_M) -> dict:
    """Table III of the twin at this friction and cogging, under `definition` (default Table III's)."""
    return {key: table_row(group, definition)
            for key, group in ensemble_repeats(friction_n_m, profiles, repeats, pool, cogging_n_m).items()}


def misfit(rows: dict, target: dict = PAPER_TABLE_III, keys=FIT_ROWS) -> float:
    """Sum over the rows and metrics of log(twin / target) squared."""
    return float(sum(np.log(rows[k][m] / target[k][m]) ** 2 for k in keys for m in METRICS))


def check_fit(candidates_n_m, coggings_n_m, repeats: int, workers: int) -> None:
    """Refuse a fit :func:`fit_friction` cannot run, in one line (python -m twin.table3_fit calls it before its folder).

    Raises
    ------
    InputError
        repeats or workers below 1, no candidate, a candidate friction or cogging negative or not a number.
    """
    if repeats < 1 or workers < 1:
        raise InputError("--repeats and --workers must be at least 1")
    values = [*candidates_n_m, *coggings_n_m]
    if not list(candidates_n_m) or not list(coggings_n_m) or any(not np.isfinite(v) or v < 0 for v in values):
        raise InputError("--friction-mnm, --cogging-mnm: every candidate must be a non-negative number")


def fit_friction(candidates_n_m, repeats: int = 10, workers: int = 1, progress=None, target: dict = PAPER_TABLE_III,
                 definition: Definition = TABLE_III, coggings_n_m=(COGGING_N_M,)) -> dict:
    """The (friction, cogging) of the grid candidates_n_m x coggings_n_m with the least misfit on the pitch rows of
    target under `definition`, the scan, and the roll rows it predicts.

    With one cogging (the default, COGGING_N_M) it is the friction alone that is fitted; with several, both.
    """
    check_fit(candidates_n_m, coggings_n_m, repeats, workers)
    scan = []
    pool = ProcessPoolExecutor(max_workers=workers) if workers > 1 else None
    try:
        for c in coggings_n_m:
            for f in candidates_n_m:
                rows = ensemble_rows(float(f), FIT_ROWS, repeats, pool, definition, float(c))
                scan.append({"friction_n_m": float(f), "cogging_n_m": float(c), "misfit": misfit(rows, target), "rows": rows})
                if progress is not None:
                    progress(scan[-1])
        best = min(scan, key=lambda r: r["misfit"])
        predicted = ensemble_rows(best["friction_n_m"], [k for k in PROFILES if k not in FIT_ROWS], repeats, pool, definition,
                                  best["cogging_n_m"])
    finally:
        if pool is not None:
            pool.shutdown()
    return {"friction_n_m": best["friction_n_m"], "cogging_n_m": best["cogging_n_m"], "scan": scan, "fitted": best["rows"],
            "predicted": predicted, "definition": definition.name}


def table_markdown(result: dict) -> str:
    """Table III of :func:`fit_friction`'s result beside the paper's: the fitted pitch rows and the predicted roll rows."""
    rows = {**result["fitted"], **result["predicted"]}
    lines = ["| profile | | MAE twin | MAE paper | MAXE twin | MAXE paper | RMSE twin | RMSE paper |", "|---|---|---|---|---|---|---|---|"]
    for key in PROFILES:
        e, q = rows[key], PAPER_TABLE_III[key]
        role = "fitted" if key in FIT_ROWS else "predicted"
        lines.append(f"| {key[1]} {key[0]} | {role} | " + " | ".join(f"{e[m]:.4f} | {q[m]:.4f}" for m in METRICS) + " |")
    return "\n".join(lines)


def write_fit(folder: str | Path, result: dict, repeats: int, command: str, wall_s: float) -> None:
    """README.md (the fit, Table III, the scan) and table3_fit.json of :func:`fit_friction`'s result into folder.

    command: the command line that made it, quoted in the README.
    """
    folder = Path(folder)
    rows = {**result["fitted"], **result["predicted"]}
    scan = ["| friction [mN m] | cogging [mN m] | misfit |", "|---|---|---|"] + [
        f"| {r['friction_n_m'] * 1e3:.2f} | {r['cogging_n_m'] * 1e3:.2f} | {r['misfit']:.4f} |" for r in result["scan"]]
    both = len({r["cogging_n_m"] for r in result["scan"]}) > 1
    readme = ["# Coulomb friction from Table III", "",
              f"`{command}` ({wall_s:.0f} s). Table III read as {result['definition']}. Fitted on the pitch rows only "
              f"(least squares of log(twin / paper) over MAE, MAXE, RMSE): friction {result['friction_n_m'] * 1e3:.2f} mN m"
              + (f", cogging {result['cogging_n_m'] * 1e3:.2f} mN m (both fitted)" if both else
                 f" (cogging {result['cogging_n_m'] * 1e3:g} mN m, an assumption)") +
              f". Ensemble average of {repeats} runs per profile; encoder noise "
              f"{ENCODER_NOISE_RAD * 1e3:g} mrad rms (an assumption, twin/validation/table3.py), every other parameter as shipped.", "",
              table_markdown(result), "", "## The scan", "", "\n".join(scan)]
    (folder / "README.md").write_text("\n".join(readme) + "\n")
    csvio.write_json(folder / "table3_fit.json", {
        "friction_n_m": result["friction_n_m"], "cogging_n_m": result["cogging_n_m"], "repeats": repeats,
        "definition": result["definition"],
        "scan": [{"friction_n_m": r["friction_n_m"], "cogging_n_m": r["cogging_n_m"], "misfit": r["misfit"]} for r in result["scan"]],
        "rows": {f"{w}_{ax}": {"role": "fitted" if (w, ax) in FIT_ROWS else "predicted", "twin": rows[(w, ax)],
                               "paper": PAPER_TABLE_III[(w, ax)]} for w, ax in PROFILES}})
