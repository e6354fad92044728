"""Array helpers that more than one floor needs."""

from __future__ import annotations

import numpy as np


def distinct_rows(keys: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(first, inverse): keys[first] are the distinct rows (N x K), each taken at its first
    occurrence, and keys[first][inverse] == keys; by one stable lexicographic sort (2-3x
    faster than `np.unique(axis=0)`, which is slower than most of the work it would save)."""
    order = np.lexsort(keys.T[::-1])
    ordered = keys[order]
    starts = np.r_[len(keys) > 0, (ordered[1:] != ordered[:-1]).any(axis=1)][:len(keys)]
    inverse = np.empty(len(keys), np.intp)
    inverse[order] = np.cumsum(starts) - 1
    return order[starts], inverse
