"""Compiled per-point loops of the PointCloud2 decoder (numba): one pass per scan each.

Each loop reads the record view's strided field columns in place (:func:`loop_column` copies
the few layouts numba does not take: non-native byte order, unaligned fields).
"""

from __future__ import annotations

import numba
import numpy as np

from motionbev_core.motion_kernels import JIT_OPTIONS


def loop_column(column: np.ndarray) -> np.ndarray:
    """A field column as the loops take it: itself when in native byte order and aligned,
    else a native-order copy (same values)."""
    if column.dtype.isnative and column.flags.aligned:
        return column
    return column.astype(column.dtype.newbyteorder("="))


@numba.njit(**JIT_OPTIONS)
def xyz_valid_into(x: np.ndarray, y: np.ndarray, z: np.ndarray, xyz: np.ndarray,
                   valid: np.ndarray) -> None:
    """xyz = float32 (x, y, z) rows; valid = finite and not exactly (0, 0, 0) (of the float32
    values, as ``valid_xyz(xyz_of(records))``)."""
    for i in range(len(x)):
        a, b, c = np.float32(x[i]), np.float32(y[i]), np.float32(z[i])
        xyz[i, 0], xyz[i, 1], xyz[i, 2] = a, b, c
        finite = np.isfinite(a) & np.isfinite(b) & np.isfinite(c)
        valid[i] = finite & ((a != 0) | (b != 0) | (c != 0))


@numba.njit(**JIT_OPTIONS)
def float_offsets_into(values: np.ndarray, nanoseconds_above: float, out: np.ndarray) -> None:
    """out = float64 values - their finite minimum, times 1e-9 when the finite span exceeds
    ``nanoseconds_above``; the values as they are when none is finite."""
    low, high, seen = np.inf, -np.inf, False
    for i in range(len(values)):
        v = np.float64(values[i])
        if np.isfinite(v):
            low, high, seen = min(low, v), max(high, v), True
    if not seen:
        for i in range(len(values)):
            out[i] = values[i]
        return
    scaled = high - low > nanoseconds_above
    for i in range(len(values)):
        v = np.float64(values[i]) - low
        out[i] = v * 1e-9 if scaled else v


@numba.njit(**JIT_OPTIONS)
def int_offsets_into(values: np.ndarray, out: np.ndarray) -> None:
    """out = float64 (integer nanoseconds - their minimum) * 1e-9 (at least one value)."""
    low = np.int64(values[0])
    for i in range(len(values)):
        low = min(low, np.int64(values[i]))
    for i in range(len(values)):
        out[i] = np.float64(np.int64(values[i]) - low) * 1e-9


def warm_up() -> None:
    """Compile (or load from the cache) the loops for the common layouts: float32 x, y, z
    in records of 16+ bytes, float32 or uint32 time, in read-only message buffers (numba
    compiles those apart) and in writable arrays."""
    rec = np.zeros(2, dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("t", "<f4"),
                             ("ns", "<u4")])
    for writeable in (True, False):
        rec.flags.writeable = writeable
        xyz_valid_into(rec["x"], rec["y"], rec["z"], np.empty((2, 3), np.float32),
                       np.empty(2, bool))
        float_offsets_into(rec["t"], 1.0, np.empty(2))
        int_offsets_into(rec["ns"], np.empty(2))
