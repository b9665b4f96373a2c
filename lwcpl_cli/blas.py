"""One BLAS thread for the small dense linear algebra of the core (threadpoolctl).

On a busy 2-core machine threaded OpenBLAS spins on the thousands of tiny products of the
estimator and the fit: a 2,000 × 19 QR took 100 ms instead of 0.4 ms (measured). The
controller is built once: ``threadpool_limits`` rescans the loaded libraries on every call
(≈0.2 ms, more than a whole split-half check), ``ThreadpoolController.limit`` does not.
"""

from __future__ import annotations

from contextlib import AbstractContextManager
from functools import lru_cache
from typing import Any

import scipy.linalg  # noqa: F401  # loads scipy's own OpenBLAS before the scan, so it is limited too
from threadpoolctl import ThreadpoolController


@lru_cache(maxsize=1)
def _controller() -> ThreadpoolController:
    return ThreadpoolController()


def one_blas_thread() -> AbstractContextManager[Any]:
    """A context in which every BLAS library loaded by numpy and scipy runs one thread."""
    return _controller().limit(limits=1, user_api="blas")
