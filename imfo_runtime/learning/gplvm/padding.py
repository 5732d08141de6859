"""Padded batch sizes: one rule for every place that pads rows so a new size seldom recompiles.

A jitted function compiles once per input shape. Padding a batch up to a *bucket* (a few sizes
per doubling) bounds both the padding and the number of compilations: with ``per_octave``
buckets per doubling the padding is below ``1 / per_octave`` of the rows. Two callers, two
rules on one function: the cached decoder (:mod:`.inference`: 8, 16, then four per octave,
<= 25 % padding) and the large-data sparse trainer (:mod:`.fit`: unpadded below its threshold,
then eight per octave, <= 12.5 %).
"""

from __future__ import annotations

import numpy as np
from jaxtyping import Array, Float

__all__ = ["bucket_size", "pad_rows"]


def bucket_size(count: int, *, per_octave: int, smallest: int = 1, exact_below: int = 0) -> int:
    """The smallest bucket >= ``count``.

    Args:
        count: rows, >= 1.
        per_octave: buckets per doubling (a power of two): the next multiple of
            2^(floor(log2 count) - log2 per_octave) above ``2 * smallest``.
        smallest: the smallest bucket; counts up to it give it, counts up to twice it give
            twice it.
        exact_below: counts below this are their own size (no padding).

    Returns:
        The padded row count (>= count).
    """
    if count < exact_below:
        return count
    if count <= 2 * smallest:
        return smallest if count <= smallest else 2 * smallest
    grain = 1 << max(0, (count - 1).bit_length() - per_octave.bit_length())
    return -(-count // grain) * grain


def pad_rows(values: Float[Array, "n ..."] | np.ndarray, size: int) -> np.ndarray:
    """``values`` with its first row repeated up to ``size`` rows (padding that stays finite)."""
    host = np.asarray(values)
    if host.shape[0] == size:
        return host
    return np.concatenate([host, np.repeat(host[:1], size - host.shape[0], axis=0)])
