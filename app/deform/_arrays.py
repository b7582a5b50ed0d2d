"""Small array helpers the hot paths share."""

from __future__ import annotations

import numpy as np


def unique(a) -> np.ndarray:
    """``np.unique(a)`` (the sorted distinct values of the flattened array) by one sort.

    numpy 2.4's ``np.unique`` of integers goes through a hash table that is 10-200 times
    slower than sorting on the arrays here (the edges of a 1M-vertex mesh: 35 s against
    0.45 s on this machine); the answer is the same.
    """
    s = np.sort(np.asarray(a).ravel())
    if len(s) < 2:
        return s
    keep = np.empty(len(s), dtype=bool)
    keep[0] = True
    np.not_equal(s[1:], s[:-1], out=keep[1:])
    return s[keep]
