"""Compiled per-point loops of the motion window (numba): image keys and per-cell height spans.

One pass per scan instead of a dozen numpy passes and two ``ufunc.at`` scatters. The reference
keys repeat the generator's float32 expressions step by step (every constant is passed as
float32, as numpy's scalar rules make them), so they are bit-identical to the numpy version;
per-cell max / min do not depend on the order of the points.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numba
import numpy as np

# numba options of every compiled loop in the package (cached on disk, GIL released)
JIT_OPTIONS: dict[str, Any] = {"nogil": True, "cache": True, "error_model": "numpy"}


# Azimuths: the keys depend on numpy's float32 ``arctan2(y, x)``, which is a scalar libm call
# per point on a CPU without AVX-512 (3.4-3.7 ms for 120k points on a quiet Zen 3; eight scans
# a push). The kernels first bin every point at ``fast_atan2(y, x)`` -/+ ATAN2_SLACK; where the
# two agree (the key is monotonic in the azimuth) numpy's value, within the slack, gives the
# same key. The rest (about 0.1 % of the points, and every point with x or y exactly 0, where
# the sign of a zero picks +-pi) are marked -1 and binned again from numpy's arctan2
# (``azimuth_binned``). Where numpy runs arctan2 on a SIMD loop (AVX-512), numpy's value is
# used: there a fused polynomial was slower (session 8: 0.65 against 0.48 ms a scan).
ATAN2_SLACK = 1e-5   # rad; fast_atan2 and numpy's float32 arctan2 are each within 3e-7 of atan2
NO_AZIMUTH = np.empty(0, dtype=np.float32)   # the ``yaw`` / ``phi`` of a first, approximate pass


def numpy_atan2_loop() -> str:
    """The loop numpy runs its float32 arctan2 on here ("baseline(...)": scalar), or "unknown"."""
    try:
        from numpy.lib.introspect import opt_func_info
        loop: str = opt_func_info(func_name="arctan2")["arctan2"]["fff"]["current"]
    except (ImportError, KeyError):   # numpy without introspection
        return "unknown"
    return loop


FUSED_ATAN2 = numpy_atan2_loop().startswith("baseline")   # bin at fast_atan2 first (above)


@numba.njit(inline="always", **JIT_OPTIONS)
def fast_atan2(y: np.float32, x: np.float32) -> np.float32:
    """float32 atan2 (within 3e-7 rad): octant reduction, then a degree-9 odd polynomial of
    atan on [-tan(pi/8), tan(pi/8)] (Cephes' atanf coefficients). Branch-free, vectorisable."""
    ax, ay = abs(x), abs(y)
    big, small = max(ax, ay), min(ax, ay)
    a = small / big if big > 0 else np.float32(0.0)
    shift = a > np.float32(0.41421356)                 # tan(pi/8)
    t = (a - np.float32(1.0)) / (a + np.float32(1.0)) if shift else a
    z = t * t
    p = ((((np.float32(8.05374449538e-2) * z - np.float32(1.38776856032e-1)) * z
           + np.float32(1.99777106478e-1)) * z - np.float32(3.33329491539e-1)) * z) * t + t
    r = p + np.float32(np.pi / 4) if shift else p
    r = np.float32(np.pi / 2) - r if ay > ax else r
    r = np.float32(np.pi) - r if x < 0 else r
    return -r if y < 0 else r


@numba.njit(inline="always", **JIT_OPTIONS)
def _floor_bin(v: np.float32, last: np.float32, cap: np.float32) -> np.int32:
    """floor(v) clamped to [-cap, last], as an int32 truncation corrected by one. (int32 all
    the way: numba makes int32 - int32 an int64, and AVX2 has no packed int64 -> float32.)"""
    v = max(min(v, last), -cap)
    i = np.int32(v)
    return np.int32(i - np.int32(1)) if np.float32(i) > v else i


@numba.njit(inline="always", **JIT_OPTIONS)
def _sure_of_bin(ok_lo: bool, ok_hi: bool, same_bin: bool, x: np.float32,
                 y: np.float32) -> bool:
    """Whether numpy's azimuth, within ATAN2_SLACK of the fused one, gives what the slack's low
    end gave: both ends inside (and in the same bin) or both outside, off the axes (where the
    sign of a zero picks +-pi)."""
    return (ok_lo == ok_hi) & (same_bin | ~ok_lo) & (x != 0) & (y != 0)


@numba.njit(**JIT_OPTIONS)
def reference_keys(x: np.ndarray, y: np.ndarray, z: np.ndarray, yaw: np.ndarray,
                   consts: np.ndarray, rows: int, cols: int, limit_yaw: bool,
                   out: np.ndarray) -> None:
    """Keys of the authors' generator image (``ReferenceImage.cell_keys``) into int32 ``out``.

    ``consts`` float32: range_min, range_max, z_min, z_max, yaw_limit, range_max - range_min.
    ``yaw`` is numpy's float32 ``arctan2(y, x)`` (numba's differs in ulps), or ``NO_AZIMUTH``
    for the approximate pass (unsure points -1, see ATAN2_SLACK). Branch-free, floors as int32
    truncations corrected by one, the key in float32 as the generator computes it (so that the
    compiler can vectorise the loop).
    """
    r_min, r_max, z_min, z_max, limit, span = (consts[0], consts[1], consts[2], consts[3],
                                               consts[4], consts[5])
    y_lo = -limit if limit_yaw else -np.float32(np.inf)
    y_hi = limit if limit_yaw else np.float32(np.inf)
    one, half = np.float32(1.0), np.float32(0.5)
    f_cols, f_rows = np.float32(cols), np.float32(rows)
    last_col, last_row = np.float32(cols - 1), np.float32(rows - 1)
    cap = np.float32(2.0**30)
    outside = np.int32(rows * cols)
    exact = len(yaw) > 0
    slack = np.float32(0.0 if exact else ATAN2_SLACK)
    for i in range(len(x)):
        rho = np.sqrt((x[i] * x[i] + y[i] * y[i]) + z[i] * z[i])
        valid = (r_min < rho) & (rho < r_max) & (z_min < z[i]) & (z[i] < z_max)
        i_col = _floor_bin((one - (rho - r_min) / span) * f_cols, last_col, cap)
        at = yaw[i] if exact else fast_atan2(y[i], x[i])
        lo, hi = at - slack, at + slack
        i_row = _floor_bin((lo / limit + one) * half * f_rows, last_row, cap)
        sure_row = i_row == _floor_bin((hi / limit + one) * half * f_rows, last_row, cap)
        ok_lo = valid & (y_lo < lo) & (lo < y_hi)
        ok_hi = valid & (y_lo < hi) & (hi < y_hi)
        sure = exact | _sure_of_bin(ok_lo, ok_hi, sure_row, x[i], y[i])
        key = np.int32(np.float32(i_row) * f_cols + np.float32(i_col))
        out[i] = (key if ok_lo else outside) if sure else np.int32(-1)


@numba.njit(**JIT_OPTIONS)
def network_keys(x: np.ndarray, y: np.ndarray, z: np.ndarray, phi: np.ndarray,
                 bounds: np.ndarray, fast: np.ndarray, exact: np.ndarray, phi_bins: int,
                 outside: int, out: np.ndarray) -> None:
    """Keys of the network's polar grid (``NetworkImage.cell_keys``) into ``out``.

    ``bounds`` float32: the closed rho_min, rho_max, z_min, z_max, phi_min, phi_max tests;
    ``fast`` float32: rho offset, phi offset, rho scale, phi scale, edge tolerance (bins);
    ``exact`` float64: rho_min, phi_min, phi_max, rho width, phi width. Bins come from float32
    rho and phi in one branch-free pass; a point within the tolerance of a bin edge is marked
    and binned in float64 afterwards (PolarGrid's steps). Points outside get ``outside``.
    ``phi`` is numpy's float32 ``arctan2(y, x)``, or ``NO_AZIMUTH`` for the approximate pass
    (unsure points, those near an edge included, -1: see ATAN2_SLACK).
    """
    # constants in locals (loads from arrays that may alias ``out`` can stop vectorisation)
    r_lo, r_hi, z_lo, z_hi, p_lo, p_hi = (bounds[0], bounds[1], bounds[2], bounds[3],
                                          bounds[4], bounds[5])
    r_off, p_off, r_scale, p_scale, tol = fast[0], fast[1], fast[2], fast[3], fast[4]
    cap = np.float32(2.0**30)
    width, key_out = np.int32(phi_bins), np.int32(outside)
    given = len(phi) > 0
    slack = np.float32(0.0 if given else ATAN2_SLACK)
    # branch-free, no reduction in the loop (a flag or-ed per point made it 5x slower);
    # int32 truncation (packed conversions)
    for i in range(len(x)):
        rho = np.sqrt(x[i] * x[i] + y[i] * y[i])
        valid = (r_lo <= rho) & (rho <= r_hi) & (z_lo <= z[i]) & (z[i] <= z_hi)
        u = min(max((rho - r_off) * r_scale, -cap), cap)
        i_u = np.int32(u)
        at = phi[i] if given else fast_atan2(y[i], x[i])
        lo, hi = at - slack, at + slack
        v = min(max((lo - p_off) * p_scale, -cap), cap)
        i_v = np.int32(v)
        sure_v = i_v == np.int32(min(max((hi - p_off) * p_scale, -cap), cap))
        ok_lo = valid & (p_lo <= lo) & (lo <= p_hi)
        ok_hi = valid & (p_lo <= hi) & (hi <= p_hi)
        sure = given | _sure_of_bin(ok_lo, ok_hi, sure_v, x[i], y[i])
        # a fraction below tol (negative coordinates included) is within float32 error of
        # an edge: key -1 marks the point for the float64 pass
        edge = ok_lo & ((u - np.float32(i_u) < tol) | (v - np.float32(i_v) < tol))
        key = np.int32(i_u * width + i_v)   # (int32: numba's int32 product is an int64)
        out[i] = np.int32(-1) if edge | ~sure else key if ok_lo else key_out
    if not given:
        return
    for j in np.flatnonzero(out < 0):   # (a branch per point over all of them: 5x slower)
        rho = np.float64(np.sqrt(x[j] * x[j] + y[j] * y[j]))
        p = min(max(np.float64(phi[j]), exact[1]), exact[2])
        out[j] = (int(np.floor((rho - exact[0]) / exact[3])) * phi_bins
                  + int(np.floor((p - exact[1]) / exact[4])))


def azimuth_binned(x: np.ndarray, y: np.ndarray, z: np.ndarray,
                   bin_points: Callable[..., None]) -> np.ndarray:
    """int32 keys that ``bin_points(x, y, z, azimuth, out)`` gives at numpy's float32
    ``arctan2(y, x)``: with FUSED_ATAN2 from the approximate pass (``NO_AZIMUTH``), its unsure
    (-1) points binned again at numpy's value."""
    keys = np.empty(len(x), dtype=np.int32)
    if not FUSED_ATAN2:
        bin_points(x, y, z, np.arctan2(y, x), keys)
        return keys
    bin_points(x, y, z, NO_AZIMUTH, keys)
    unsure = np.flatnonzero(keys < 0)
    if len(unsure):
        ux, uy, uz = x[unsure], y[unsure], z[unsure]
        exact = np.empty(len(unsure), dtype=keys.dtype)
        bin_points(ux, uy, uz, np.arctan2(uy, ux), exact)
        keys[unsure] = exact
    return keys


@numba.njit(**JIT_OPTIONS)
def transform_points(t: np.ndarray, xyz: np.ndarray, out: np.ndarray) -> None:
    """out = t[:, :3] @ xyz + t[:, 3:] for float32 [3, 4] ``t`` and points [3, M], in float32."""
    for i in range(xyz.shape[1]):
        x, y, z = xyz[0, i], xyz[1, i], xyz[2, i]
        for r in range(3):
            out[r, i] = t[r, 3] + ((t[r, 0] * x + t[r, 1] * y) + t[r, 2] * z)


@numba.njit(**JIT_OPTIONS)
def gather_into(image: np.ndarray, keys: np.ndarray, out: np.ndarray) -> None:
    """out[i] = image[keys[i]] (keys past the end clipped to the last cell): one channel, a
    contiguous row of a channel-major [C, M] array (a column of [M, C] would write a cache line
    per point and channel)."""
    last = len(image) - 1
    for i in range(len(keys)):
        out[i] = image[min(keys[i], last)]


@numba.njit(**JIT_OPTIONS)
def point_major_into(channels: np.ndarray, out: np.ndarray) -> None:
    """out[i, c] = channels[c, i]: channel-major [C, M] to the [M, C] rows the network takes."""
    for i in range(channels.shape[1]):
        for c in range(channels.shape[0]):
            out[i, c] = channels[c, i]


@numba.njit(**JIT_OPTIONS)
def span_into(keys: np.ndarray, z: np.ndarray, bounds: np.ndarray) -> None:
    """bounds[k] = (max(bounds[k, 0], z), min(bounds[k, 1], z)) for every point (key k); one
    [cells, 2] array, so that each point touches one cache line."""
    for i in range(len(keys)):       # branch-free (the comparisons are unpredictable)
        k, v = keys[i], z[i]
        top, bottom = bounds[k, 0], bounds[k, 1]
        bounds[k, 0] = v if v > top else top
        bounds[k, 1] = v if v < bottom else bottom


@numba.njit(**JIT_OPTIONS)
def residual_into(minuend: np.ndarray, subtrahend: np.ndarray, rows: int, cols: int,
                  range_axis: int, far_first: bool, limits: np.ndarray, occlusion: bool,
                  out: np.ndarray) -> None:
    """out = minuend - subtrahend (float32 [rows * cols + 1] height spans, the last cell
    outside the image) where the minuend lies in [low, high] and ratio * minuend >= subtrahend
    (``limits`` float32: low, high, ratio), and, with ``occlusion``, an image cell is not
    farther than the farthest non-zero subtrahend cell of its angular line (range varies along
    ``range_axis``; index 0 is the far end when ``far_first``); 0 elsewhere. One pass for the
    line limits (from the far end, stopping where it can) and one for the cells, where numpy
    took a dozen."""
    low, high, ratio = limits[0], limits[1], limits[2]
    n_range = rows if range_axis == 0 else cols
    # per angular line, the farthest occupied cell as its distance from the far end (n_range
    # for an empty line); a cell nearer to the far end than that is occluded
    reach = np.full(cols if range_axis == 0 else rows, 0 if not occlusion else n_range,
                    dtype=np.int32)
    if occlusion and range_axis == 1:       # lines are rows: stop at the first occupied cell
        for r in range(rows):
            for d in range(cols):
                if subtrahend[r * cols + (d if far_first else cols - 1 - d)] != 0:
                    reach[r] = d
                    break
    elif occlusion:                         # lines are columns: rows from the far end
        unset = cols
        for d in range(rows):
            base = (d if far_first else rows - 1 - d) * cols
            for c in range(cols):
                if reach[c] == n_range and subtrahend[base + c] != 0:
                    reach[c] = d
                    unset -= 1
            if unset == 0:
                break
    for r in range(rows):
        for c in range(cols):
            k = r * cols + c
            top, bottom = minuend[k], subtrahend[k]
            if range_axis == 0:
                near = (r if far_first else rows - 1 - r) >= reach[c]
            else:
                near = (c if far_first else cols - 1 - c) >= reach[r]
            keep = (top >= low) & (top <= high) & (ratio * top >= bottom) & near
            out[k] = top - bottom if keep else np.float32(0)
    top, bottom = minuend[rows * cols], subtrahend[rows * cols]   # outside: never occluded
    keep = (top >= low) & (top <= high) & (ratio * top >= bottom)
    out[rows * cols] = top - bottom if keep else np.float32(0)


@numba.njit(**JIT_OPTIONS)
def spans_of(bounds: np.ndarray, out: np.ndarray) -> None:
    """out[k] = max z - min z of cell k from its ``span_into`` bounds, 0 where empty; the last
    cell (points outside the image) is 0."""
    for k in range(len(out) - 1):
        span = bounds[k, 0] - bounds[k, 1]
        out[k] = span if span > 0 else 0
    out[len(out) - 1] = 0


def warm_up() -> None:
    """Compile (or load from the cache) the kernels on a few points."""
    xyz = np.ones((3, 4), dtype=np.float32)
    keys = np.empty(4, dtype=np.int32)
    consts = np.array([0, 60, -4, 2, np.pi, 60], dtype=np.float32)
    reference_keys(xyz[0], xyz[1], xyz[2], xyz[0], consts, 4, 4, False, keys)
    network_keys(xyz[0], xyz[1], xyz[2], xyz[0], consts, consts[:5], consts.astype(np.float64),
                 4, 16, keys)
    span_into(keys, xyz[2], np.zeros((17, 2), np.float32))
    spans_of(np.zeros((17, 2), np.float32), np.zeros(17, np.float32))
    residual_into(np.zeros(17, np.float32), np.zeros(17, np.float32), 4, 4, 0, False,
                  np.zeros(3, np.float32), True, np.zeros(17, np.float32))
    transform_points(np.zeros((3, 4), np.float32), xyz, np.empty_like(xyz))
    gather_into(np.zeros(17, np.float32), keys, np.zeros(4, np.float32))
    point_major_into(np.zeros((2, 4), np.float32), np.zeros((4, 2), np.float32))
