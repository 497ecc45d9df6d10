"""Table III's irregular rows over the wave's phase draws: how much of those rows is the rig, how much the draw.

The paper's irregular profile (eq. 15) has 50 phases "randomly assigned between
0 and 2 pi" and amplitude arrays AF_i, AP_i it does not give; the twin's is
seed 0's draw of the phases on an assumed spectrum (waves.toml). This module
runs Table III's irregular rows as twin.validation.table3 does (one table, the
encoder noise's seed varying, read as the rig logged it) for many phase draws
on one rig, and the profiles alone (their speeds, to which the errors are
nearly proportional) for other spectra, and says where the paper's numbers
stand among the twin's draws (docs/fidelity.md, "Why the twin's roll rows are
milder"). tools/table3_phase_draws.py prints the tables and draws the figure.
"""

from __future__ import annotations

import dataclasses
from concurrent.futures import ProcessPoolExecutor

import numpy as np

from twin.errors import InputError
from twin.validation import table3

AXES = ("pitch", "roll")
# Issue 30's acceptance: a Table III number is reproduced when within 15 % of the paper's.
TOLERANCE = 0.15
DURATION_S = 20.0  # the paper's profiles: "a 20-second interval" (section IV)


def check_draws(draws: int, repeats: int) -> None:
    """Refuse a draw count or a repeat count below 1, in one line."""
    if draws < 1 or repeats < 1:
        raise InputError("--draws and --repeats must be at least 1")


def draw_rows(draws: int, repeats: int, friction_n_m: float, cogging_n_m: float,
              pool: ProcessPoolExecutor | None = None) -> dict[str, list[dict[str, float]]]:
    """Each axis's irregular Table III row (table3.TABLE_III's reading) for phase draws 0 .. draws - 1.

    Draw k is the irregular table of seed k (its 50 phases from np.random.default_rng(k), as twin.run
    --seed k makes it); each row is the ensemble average of `repeats` runs of that table, the encoder
    noise's seed 0 .. repeats - 1, at this friction and cogging.
    """
    check_draws(draws, repeats)
    jobs = [("irregular", axis, s, friction_n_m, cogging_n_m, d) for axis in AXES for d in range(draws) for s in range(repeats)]
    runs = list(pool.map(table3.run_repeat, jobs) if pool is not None else map(table3.run_repeat, jobs))
    out: dict[str, list[dict[str, float]]] = {}
    for i, axis in enumerate(AXES):
        mine = runs[i * draws * repeats:(i + 1) * draws * repeats]
        out[axis] = [table3.table_row(mine[d * repeats:(d + 1) * repeats]) for d in range(draws)]
    return out


def ratios(rows: dict[str, list[dict[str, float]]]) -> list[dict[str, float]]:
    """Per draw, roll's metric over pitch's (the same phases on both axes, as the paper's "same inputs" reads)."""
    return [{m: r[m] / p[m] for m in table3.METRICS} for p, r in zip(rows["pitch"], rows["roll"])]


def cross_ratios(rows: dict[str, list[dict[str, float]]]) -> dict[str, np.ndarray]:
    """Roll's metric over pitch's for every pair of different draws (the phases drawn apart for each axis)."""
    n = len(rows["pitch"])
    return {m: np.array([rows["roll"][j][m] / rows["pitch"][i][m] for i in range(n) for j in range(n) if i != j])
            for m in table3.METRICS}


def standing(values, paper_value: float, tolerance: float = TOLERANCE) -> dict[str, float]:
    """Where the paper's number stands among the twin's draws.

    Returns the draws' min, median and max, the share of draws below the paper's value (its percentile)
    and the share within `tolerance` of it.
    """
    v = np.asarray(values, dtype=float)
    return {"min": float(v.min()), "median": float(np.median(v)), "max": float(v.max()),
            "below": float(np.mean(v < paper_value)),
            "within": float(np.mean(np.abs(v / paper_value - 1.0) <= tolerance))}


def profile_speeds(axis: str, seed: int, wave: str = "irregular", irregular=None) -> tuple[float, float]:
    """Mean and largest |angular rate| [rad/s] of a 20 s profile of the ship model (irregular: seed's phases)."""
    from twin.sea import profile, ship, waves

    regular, shipped = waves.load_waves()
    source = profile.model_source_of(axis, wave, DURATION_S, seed, ship.load_ship(axis), regular, irregular or shipped)
    rate = np.abs(source.whole().rate_rad_s)
    return float(rate.mean()), float(rate.max())


def speed_ratios(spectrum: str, peak_rad_s: float, draws: int) -> np.ndarray:
    """Per phase draw (0 .. draws - 1), roll's mean and largest |rate| over pitch's (draws x 2) on this spectrum.

    The waves.toml irregular wave with its spectrum and peak frequency replaced (Hs and the rest kept).
    """
    from twin.sea import waves

    _, shipped = waves.load_waves()
    wave = dataclasses.replace(shipped, spectrum=spectrum, peak_period_s=2.0 * np.pi / peak_rad_s)
    out = np.empty((draws, 2))
    for d in range(draws):
        pitch, roll = (profile_speeds(axis, d, "irregular", wave) for axis in AXES)
        out[d] = roll[0] / pitch[0], roll[1] / pitch[1]
    return out
