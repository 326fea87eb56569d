"""The ``causal`` motion mode: multi-channel motion features with no future scan.

``delayed`` gives scan j the residuals of the N windows it belongs to, which needs N - 1 newer
scans; ``no_delay`` gives the newest scan only the "appeared" image of its own window (D0).
``causal`` keeps the residual images of the last windows, each computed when its newest scan
arrived (so from scans up to and including that one), and samples them at the newest scan's
points, brought into the frame of the image's newest scan:

- channel k < n_last: the "appeared" image of the window that ended k scans ago;
- channel n_last + k, k < n_prev: the "vanished" image of the window that ended k scans ago.

Channel 0 is therefore ``no_delay``'s D0 (start-up windows included: from the second scan on,
the scans held so far). Images not computed yet (older than the start or a reset) give zeros.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable

import numpy as np

from motionbev_core.motion_kernels import gather_into

# maps T_frame_newest (float64 [4, 4]) to the image keys of the newest scan's points in that frame
KeysIn = Callable[[np.ndarray], np.ndarray]


class CausalChannels:
    """The last residual images and their poses; fills the newest scan's causal channels."""

    def __init__(self, n_last: int, n_prev: int) -> None:
        self.n_last, self.n_prev = n_last, n_prev
        self._images: deque[tuple[np.ndarray, np.ndarray, np.ndarray]] = deque(
            maxlen=max(n_last, n_prev))

    def clear(self) -> None:
        self._images.clear()

    def update(self, appeared: np.ndarray, vanished: np.ndarray, pose: np.ndarray,
               keys: np.ndarray, keys_in: KeysIn, out: np.ndarray) -> int:
        """Add the images of the window the newest scan (pose ``pose``, image keys ``keys``)
        closes, then write its channels into ``out`` (float32 [n_last + n_prev, M],
        channel-major); returns
        how many channels it wrote (fewer while fewer windows are stored)."""
        written = 0
        self._images.appendleft((np.linalg.inv(pose), appeared, vanished))
        for k, (world_to_k, old_appeared, old_vanished) in enumerate(self._images):
            keys_k = keys if k == 0 else keys_in(world_to_k @ pose)
            if k < self.n_last:
                gather_into(old_appeared, keys_k, out[k])
                written += 1
            if k < self.n_prev:
                gather_into(old_vanished, keys_k, out[self.n_last + k])
                written += 1
        return written
