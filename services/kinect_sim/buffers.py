"""Reused image buffers: a frame's worth of fresh memory costs more to fault in than to fill.

On this kind of machine (a VM) every first touch of a 4 KB page costs about a microsecond, so a
640x480 frame's fresh arrays (points, depth, noise state: ~8 MB) cost 4-5 ms of page faults, as much
as the work that fills them. An :class:`ArrayPool` hands out an array again once nothing but the pool
refers to it any more (the frame that carried it was published and dropped), so steady-state frames
touch no new pages.
"""

from __future__ import annotations

import sys

import numpy as np

# References to an idle pooled array: the pool's list, the loop variable, getrefcount's own argument.
_IDLE_REFERENCES = 3


class ArrayPool:
    """Arrays of one shape and dtype, reused once their users have let go of them."""

    def __init__(self, shape: tuple[int, ...], dtype: np.dtype | type, keep: int = 4) -> None:
        self.shape = shape
        self.dtype = np.dtype(dtype)
        self.keep = keep  # at most this many arrays are kept for reuse; more in use are just allocated
        self._arrays: list[np.ndarray] = []

    def take(self) -> np.ndarray:
        """An array nobody else refers to (contents undefined): a pooled one if any is idle."""
        for array in self._arrays:
            # Only an idle array has no other referent, so no other thread can be about to use it.
            if sys.getrefcount(array) <= _IDLE_REFERENCES:
                return array
        array = np.empty(self.shape, self.dtype)
        if len(self._arrays) < self.keep:
            self._arrays.append(array)
        return array
