"""The ship model of the paper's section II: coupled heave-pitch and heave-roll.

Each axis is a two-degree-of-freedom linear system (eq. 1 for pitch, eq. 2 for
roll) in heave h [m] and angle theta [rad]:

    M [h'', theta'']^T + D [h', theta']^T + C [h, theta]^T = [F(t), P(t)]^T

with M = [[m_s + m33, m35], [m53, I + I55]], D = [[d33, d35], [d53, d55]] and
C = [[c33, c35], [c53, c55]] (eq. 5). With the state
x = [h, h', theta, theta']^T (eq. 3), x' = A x + B u, u = [F, P]^T (eq. 4).

The printed eq. (8) and (12) are garbled (their entries are laid out as an
8 x 2 array); A and B here are derived from eq. (5)-(7) instead:
A's rows 2 and 4 are -M^-1 C and -M^-1 D interleaved, B's are M^-1.
Their entries agree with the printed expressions, e.g.
A[1, 0] = (-M22 c33 + m35 c53) / Delta.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from twin.errors import InputError
from twin.params import build, default_path, path_arg, read_toml, require_positive, validate

AXES = ("pitch", "roll")


@dataclass(frozen=True)
class ShipParams:
    """Table II coefficients of one axis (pitch: eq. 1; roll: eq. 2)."""

    ship_mass_kg: float  # m_s
    heave_added_mass_kg: float  # m33
    heave_damping_n_s_m: float  # d33
    heave_stiffness_n_m: float  # c33
    inertia_kg_m2: float  # I_p or I_r
    added_inertia_kg_m2: float  # I55 or I44
    damping_n_m_s_rad: float  # d55 or d44
    stiffness_n_m_rad: float  # c55 or c44
    coupling_mass_kg_m: float  # m35 = m53 (m34 = m43)
    coupling_damping_n_s: float  # d35 = d53
    coupling_stiffness_n: float  # c35 = c53

    def __post_init__(self) -> None:
        validate(self)  # the one set of rules (twin/params.py): TOML, command line and dataclasses.replace alike

    def check(self, where: str) -> None:
        """Refuse a ship with no mass or inertia, or a singular mass matrix (eq. 4 needs M invertible)."""
        for name in ("ship_mass_kg", "inertia_kg_m2"):
            require_positive(getattr(self, name), f"{where}: key '{name}'")
        if abs(np.linalg.det(self.mass_matrix())) <= 0:
            raise InputError(f"{where}: the mass matrix M is singular (eq. 4 needs it invertible)")

    def mass_matrix(self) -> np.ndarray:
        """M of eq. (5)."""
        return np.array(
            [
                [self.ship_mass_kg + self.heave_added_mass_kg, self.coupling_mass_kg_m],
                [self.coupling_mass_kg_m, self.inertia_kg_m2 + self.added_inertia_kg_m2],
            ]
        )

    def damping_matrix(self) -> np.ndarray:
        """D of eq. (7)."""
        return np.array(
            [
                [self.heave_damping_n_s_m, self.coupling_damping_n_s],
                [self.coupling_damping_n_s, self.damping_n_m_s_rad],
            ]
        )

    def stiffness_matrix(self) -> np.ndarray:
        """C of eq. (7)."""
        return np.array(
            [
                [self.heave_stiffness_n_m, self.coupling_stiffness_n],
                [self.coupling_stiffness_n, self.stiffness_n_m_rad],
            ]
        )


def load_ship(axis: str, path: str | Path | None = None) -> ShipParams:
    """Table II coefficients for `axis` ('pitch' or 'roll') from a ship TOML file."""
    check_axis(axis)
    path = path_arg(path, "the ship parameter file") if path is not None else default_path("ship")
    table = read_toml(path)
    if axis not in table:
        raise InputError(f"{path}: missing table [{axis}]")
    for key in table:
        if key not in AXES:
            raise InputError(f"{path}: unknown table [{key}]")
    return build(ShipParams, table[axis], f"{path} [{axis}]")  # checked as it is made (ShipParams.check)


def check_axis(axis: str) -> None:
    if axis not in AXES:
        raise InputError(f"unknown axis '{axis}': use pitch or roll")


def state_space(params: ShipParams) -> tuple[np.ndarray, np.ndarray]:
    """A (4 x 4) and B (4 x 2) of eq. (4) for the state [h, h', theta, theta']."""
    m_inv = np.linalg.inv(params.mass_matrix())  # eq. (6)
    k = -m_inv @ params.stiffness_matrix()
    c = -m_inv @ params.damping_matrix()
    a = np.zeros((4, 4))
    a[0, 1] = 1.0
    a[2, 3] = 1.0
    # Rows 1 and 3 are the accelerations h'' and theta'' of eq. (7).
    a[1] = [k[0, 0], c[0, 0], k[0, 1], c[0, 1]]
    a[3] = [k[1, 0], c[1, 0], k[1, 1], c[1, 1]]
    b = np.zeros((4, 2))
    b[1] = m_inv[0]
    b[3] = m_inv[1]
    return a, b


def frequency_response(params: ShipParams, omega_rad_s: float) -> np.ndarray:
    """Complex 2 x 2 response [h, theta] per unit [F, P] at omega, from eq. (5).

    Solves (-w^2 M + j w D + C) X = U directly in the second-order form, an
    independent route from the state-space matrices used to integrate.
    """
    w = omega_rad_s
    z = -(w**2) * params.mass_matrix() + 1j * w * params.damping_matrix() + params.stiffness_matrix()
    return np.linalg.inv(z)
