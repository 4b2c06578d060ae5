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


# numpy reduces along a short axis (the 3 corners of a face, the 3 coordinates of a point)
# through its general reduction machinery, 3-6 times slower on mesh-sized arrays than combining
# the three slices elementwise (numpy 2.4.6, 2 cores, 871k faces: a face's box corner
# ``tri.min(axis=1)`` 110 against 29 ms, ``np.all(b, axis=1)`` on (F, 3) 58 against 9 ms,
# ``np.linalg.norm(x, axis=1)`` on 2M points 68 against 25 ms). The helpers below give the same
# values bit for bit: min and max and the logical ones trivially, the norm because numpy sums
# three squares in the same order (tested).

def min3(a: np.ndarray) -> np.ndarray:
    """``a.min(axis=1)`` for ``a`` of shape ``(N, 3, ...)``."""
    return np.minimum(np.minimum(a[:, 0], a[:, 1]), a[:, 2])


def max3(a: np.ndarray) -> np.ndarray:
    """``a.max(axis=1)`` for ``a`` of shape ``(N, 3, ...)``."""
    return np.maximum(np.maximum(a[:, 0], a[:, 1]), a[:, 2])


def any3(b: np.ndarray) -> np.ndarray:
    """``b.any(axis=1)`` for a boolean ``b`` of shape ``(N, 3)``."""
    return b[:, 0] | b[:, 1] | b[:, 2]


def all3(b: np.ndarray) -> np.ndarray:
    """``b.all(axis=1)`` for a boolean ``b`` of shape ``(N, 3)``."""
    return b[:, 0] & b[:, 1] & b[:, 2]


def norm3(x: np.ndarray) -> np.ndarray:
    """``np.linalg.norm(x, axis=1)`` for real ``x`` of shape ``(N, 3)``, bit for bit."""
    x0, x1, x2 = x[:, 0], x[:, 1], x[:, 2]
    return np.sqrt(x0 * x0 + x1 * x1 + x2 * x2)
