"""The IMU model's recursive filters: cascaded biquads and a first-order recursion, compiled.

twin/sensor/_iir.c runs both with scipy.signal's own order of operations, so the
results are the same to the last bit as scipy.signal.sosfilt and lfilter
(tests/test_iir.py holds them to it), at C speed and without importing
scipy.signal, which costs 0.8-2.5 s of import (scipy 1.17's array-API layer)
on a process that runs for 1-2 s. Where no C compiler is found, scipy.signal
does the work: the same bits, only a slower start.
"""

from __future__ import annotations

import ctypes
from pathlib import Path

import numpy as np

SOURCE = Path(__file__).with_name("_iir.c")

_lib = None  # the loaded library; False once it could not be built


def _load():
    """The compiled filters, or None where they cannot be built (then scipy.signal serves)."""
    global _lib
    if _lib is None:
        from twin.rig import fastloop  # the builder; it imports mujoco, which the filters do not need

        try:
            lib = ctypes.CDLL(str(fastloop.build(SOURCE)))
        except (fastloop.FastLoopUnavailable, OSError):
            _lib = False
            return None
        i64, ptr = ctypes.c_int64, ctypes.c_void_p
        lib.twin_sosfilt.restype = None
        lib.twin_sosfilt.argtypes = [ptr, i64, ptr, i64, i64, ptr]
        lib.twin_first_order.restype = ctypes.c_double
        lib.twin_first_order.argtypes = [ctypes.c_double, ctypes.c_double, ptr, ptr, i64]
        _lib = lib
    return _lib or None


def compiled() -> bool:
    """Whether the C filters are in use here (else scipy.signal's)."""
    return _load() is not None


def steady_state(sos: np.ndarray) -> np.ndarray:
    """Delays (n_sections, 2) of the sections at rest under a constant unit input.

    What scipy.signal.sosfilt_zi gives, in closed form: a section at rest has
    output y = H(1) = sum(b) / sum(a), so its delays are z0 = y - b0 and
    z1 = b2 - a2 y; the next section sees y as its input.
    """
    zi = np.empty((len(sos), 2))
    scale = 1.0
    for s, (b0, b1, b2, a0, a1, a2) in enumerate(np.asarray(sos, dtype=float)):
        y = (b0 + b1 + b2) / (a0 + a1 + a2)
        zi[s] = scale * (y - b0), scale * (b2 - a2 * y)
        scale *= y
    return zi


def sosfilt(sos: np.ndarray, x: np.ndarray, zi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Filter the columns of x (N, C) through the sections; zi (C, n_sections, 2) is each column's state.

    Returns the filtered (N, C) and the state after the last sample, as
    scipy.signal.sosfilt(sos, x, axis=0, zi=zi.transpose(1, 2, 0)) would.
    """
    sos = np.ascontiguousarray(sos, dtype=np.float64)
    if sos.ndim != 2 or sos.shape[1] != 6 or np.any(sos[:, 3] != 1.0):
        raise ValueError(f"sos must be (n_sections, 6) with a0 == 1, got shape {sos.shape}")
    y = np.array(x, dtype=np.float64, order="C")  # a copy: filtered in place
    z = np.array(zi, dtype=np.float64, order="C")
    n, c = y.shape
    if z.shape != (c, len(sos), 2):
        raise ValueError(f"zi must be ({c}, {len(sos)}, 2) for {c} columns, got {z.shape}")
    lib = _load()
    if lib is None:
        from scipy import signal

        out, zf = signal.sosfilt(sos, y, axis=0, zi=z.transpose(1, 2, 0))
        return out, np.ascontiguousarray(zf.transpose(2, 0, 1))
    for i in range(c):
        lib.twin_sosfilt(sos.ctypes.data, len(sos), y.ctypes.data + 8 * i, n, c, z[i].ctypes.data)
    return y, z


def first_order(phi: np.ndarray, first: np.ndarray, innovations: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """States b_0 = first, b_{k+1} = phi b_k + e_k for the M samples of a chunk, per channel.

    innovations is (C, M) with M >= 1, phi and first (C,). Returns the (C, M)
    states and the state for the next chunk's first sample. The recursion is
    lfilter([1], [1, -phi])'s, operation for operation, so chunking a run
    does not change a bit.
    """
    e = np.ascontiguousarray(innovations, dtype=np.float64)
    c, m = e.shape
    if m < 1:
        raise ValueError("first_order needs at least one sample per channel")
    out = np.empty_like(e)
    nxt = np.empty(c)
    lib = _load()
    for i in range(c):
        if lib is not None:
            nxt[i] = lib.twin_first_order(float(phi[i]), float(first[i]), e[i].ctypes.data, out[i].ctypes.data, m)
            continue
        from scipy import signal

        out[i] = signal.lfilter([1.0], [1.0, -phi[i]], np.concatenate(([first[i]], e[i, : m - 1])))
        nxt[i] = e[i, m - 1] + phi[i] * out[i, m - 1]
    return out, nxt
