"""Thread count for numba kernels, taken from the environment.

``PFMOCAP_THREADS`` (or numba's own ``NUMBA_NUM_THREADS``) sets how many threads the
parallel kernels use; the default is every core numba sees.
"""

from __future__ import annotations

import os


def configure_threads(n: int | None = None) -> int:
    """Set numba's thread count (``n`` or ``$PFMOCAP_THREADS``) and return the count in force."""
    import numba

    if n is None:
        env = os.environ.get("PFMOCAP_THREADS")
        n = int(env) if env else numba.config.NUMBA_NUM_THREADS
    n = max(1, min(int(n), numba.config.NUMBA_NUM_THREADS))
    numba.set_num_threads(n)
    return n
