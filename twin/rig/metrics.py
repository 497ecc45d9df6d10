"""Tracking metrics in the form of the paper's Table III (MAE, MAXE, RMSE, in rad)."""

from __future__ import annotations

import numpy as np


def tracking(error_rad: np.ndarray) -> dict[str, float]:
    """MAE, MAXE (largest |error|) and RMSE of a tracking error series [rad]."""
    e = np.asarray(error_rad, dtype=float)
    return {"mae_rad": float(np.mean(np.abs(e))), "maxe_rad": float(np.max(np.abs(e))), "rmse_rad": float(np.sqrt(np.mean(e**2)))}


def table_iii_row(m: dict[str, float]) -> str:
    return f"MAE {m['mae_rad']:.4f}  MAXE {m['maxe_rad']:.4f}  RMSE {m['rmse_rad']:.4f}  (rad)"
