"""Threads for an evaluation's independent reproductions (Table I's copies, the held-out cases).

A reproduction spends its time in two places that do not hold Python's GIL together: the JAX
projection into HLS (compiled code, the GIL released while it runs) and the IK along the path
(MuJoCo calls and small NumPy steps, mostly under the GIL). Two threads overlap one's projection
with the other's IK: measured on 2 cores, ``imfo evaluate`` of ``imfo run`` 1.4x faster with
figures identical. Every item is computed exactly as alone (FK/IK keep one ``MjData`` per thread,
the model's caches are filled idempotently), and results come back in input order, so the output
does not depend on the number of workers.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ThreadPoolExecutor
from typing import TypeVar

from imfo_runtime.errors import InputError
from imfo_runtime.learning.gplvm.blas import pinned_blas_threads

__all__ = ["MAX_WORKERS", "map_in_threads", "resolve_workers"]

MAX_WORKERS = 2
"""Default thread count: more than two did not help on 2 cores (the GIL-bound IK saturates)."""

Item = TypeVar("Item")
Result = TypeVar("Result")


def resolve_workers(workers: int | None) -> int:
    """``workers`` checked (an int >= 1), or None -> one per core, at most :data:`MAX_WORKERS`."""
    if workers is None:
        return max(1, min(MAX_WORKERS, os.cpu_count() or 1))
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise InputError(f"workers: value {workers!r} is not an integer >= 1")
    return workers


@contextlib.contextmanager
def map_in_threads(workers: int | None
                   ) -> Iterator[Callable[[Callable[[Item], Result], Sequence[Item]], list[Result]]]:
    """A ``map(fn, items) -> list`` over ``workers`` threads (in order; the first error raised).

    Args:
        workers: threads (None: :func:`resolve_workers`'s default; 1 maps in the caller's thread).

    Yields:
        The mapping function, valid inside the ``with`` block.
    """
    count = resolve_workers(workers)
    # One BLAS thread for every item, alone or not: the count is process-wide, and two
    # threads' own scopes would change it under each other (figures differed in the last bits).
    with pinned_blas_threads(1):
        if count == 1:
            yield lambda fn, items: [fn(item) for item in items]
            return
        with ThreadPoolExecutor(max_workers=count, thread_name_prefix="imfo-eval") as pool:
            yield lambda fn, items: list(pool.map(fn, items))
