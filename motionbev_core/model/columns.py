"""Compiled per-point loops of the network's CPU inference path (numba): the occupied BEV
columns, the column max and the per-point logit margin.

The network's own versions (``network.occupied_columns``, ``column_max``, the final
``index_select``) are what training differentiates through; at inference these loops give the
same values (a max does not depend on the order of its operands) at about a tenth of the time
of torch's ``scatter_reduce`` on CPU (0.7 against 7.5 ms for 120k x 8 values, one thread).
The compiled loops write into arrays allocated here: a compiled function that returns a new
array calls back into Python to box it, and a Ctrl-C that lands there comes out as a
SystemError instead of a KeyboardInterrupt.
"""

from __future__ import annotations

import numba
import numpy as np

from motionbev_core.motion_kernels import JIT_OPTIONS


def occupied_columns(keys: np.ndarray, n_cells: int) -> tuple[np.ndarray, np.ndarray]:
    """(sorted distinct ``keys`` [U], each key's position among them [M]) for int64 keys in
    [0, n_cells): ``np.unique(keys, return_inverse=True)`` through a dense table."""
    slot = np.full(n_cells, -1, dtype=np.int64)
    columns = np.empty(_number_cells(keys, slot), dtype=np.int64)
    inverse = np.empty(len(keys), dtype=np.int64)
    _columns_and_inverse(keys, slot, columns, inverse)
    return columns, inverse


@numba.njit(**JIT_OPTIONS)
def _number_cells(keys: np.ndarray, slot: np.ndarray) -> int:
    """slot[cell] = the rank of each occupied cell (-1 elsewhere); returns how many."""
    for k in keys:
        slot[k] = 0
    count = 0
    for cell in range(len(slot)):
        if slot[cell] == 0:
            slot[cell] = count
            count += 1
    return count


@numba.njit(**JIT_OPTIONS)
def _columns_and_inverse(keys: np.ndarray, slot: np.ndarray, columns: np.ndarray,
                         inverse: np.ndarray) -> None:
    for cell in range(len(slot)):
        if slot[cell] >= 0:
            columns[slot[cell]] = cell
    for i in range(len(keys)):
        inverse[i] = slot[keys[i]]


def column_max(values: np.ndarray, inverse: np.ndarray, n_columns: int) -> np.ndarray:
    """Element-wise max of the float32 rows ``values`` [M, C] over the points of each column
    (``inverse`` [M]) -> [n_columns, C]; -inf where a column has no point."""
    out = np.full((n_columns, values.shape[1]), -np.inf, dtype=np.float32)
    max_into(out, values, inverse)
    return out


@numba.njit(**JIT_OPTIONS)
def max_into(out: np.ndarray, values: np.ndarray, inverse: np.ndarray) -> None:
    """out[inverse[i]] = max(out[inverse[i]], values[i]) element-wise, for every row i."""
    for i in range(values.shape[0]):
        row = out[inverse[i]]
        for c in range(values.shape[1]):
            v = values[i, c]
            if v > row[c]:
                row[c] = v


def point_margins(head: np.ndarray, inverse: np.ndarray, z_index: np.ndarray) -> np.ndarray:
    """moving - static logit of each point, from the column head output [U, 2Z] (channel
    2z + class) at its column ``inverse`` [M] and height bin ``z_index`` [M]."""
    out = np.empty(len(inverse), dtype=np.float32)
    _margins_into(head, inverse, z_index, out)
    return out


@numba.njit(**JIT_OPTIONS)
def _margins_into(head: np.ndarray, inverse: np.ndarray, z_index: np.ndarray,
                  out: np.ndarray) -> None:
    for i in range(len(inverse)):
        channel = 2 * z_index[i]
        out[i] = head[inverse[i], channel + 1] - head[inverse[i], channel]


def warm_up() -> None:
    """Compile (or load from the cache) the loops on a few points."""
    columns, inverse = occupied_columns(np.array([3, 1, 3], dtype=np.int64), 4)
    column_max(np.zeros((3, 2), np.float32), inverse, len(columns))
    z_index = np.zeros((3, 3), np.int64)[:, 2]   # a column of the [M, 3] voxel index, as used
    point_margins(np.zeros((2, 4), np.float32), inverse, z_index)
