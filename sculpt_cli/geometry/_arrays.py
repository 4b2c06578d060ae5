"""Array helpers where numpy's general routine takes a slow path on mesh-sized arrays."""

from __future__ import annotations

import numpy as np


def unique_ints(a) -> np.ndarray:
    """The sorted distinct values of an integer (or boolean) array of any shape: what
    ``np.unique(a)`` returns, found by one sort and a comparison of neighbours.

    numpy 2.3 and later find plain ``np.unique``'s values of an integer array with a hash
    table, which on a mesh's index arrays is several times slower than sorting them (numpy
    2.4.6, 2 cores: the 2.6 million edge keys of an 870k-face scan 1.12 s against 0.05 s, its
    face array 0.24 s against 0.05 s). Other dtypes go to ``np.unique`` itself.
    """
    x = np.asarray(a)
    if x.dtype.kind not in "iub":
        return np.unique(x)
    s = np.sort(x, axis=None)
    if len(s) < 2:
        return s
    keep = np.empty(len(s), dtype=bool)
    keep[0] = True
    np.not_equal(s[1:], s[:-1], out=keep[1:])
    return s[keep]
