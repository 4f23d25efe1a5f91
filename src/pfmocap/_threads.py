"""Thread count for numba kernels, taken from the environment.

``PFMOCAP_THREADS`` (or numba's own ``NUMBA_NUM_THREADS``) sets how many threads the
parallel kernels use; the default is every core numba sees. :func:`default_wait_policy` (run
when ``pfmocap`` is imported) makes idle OpenMP threads sleep instead of spin.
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


def default_wait_policy() -> str | None:
    """``OMP_WAIT_POLICY=PASSIVE`` unless the user chose a policy; returns the policy set, or None.

    numba's ``omp`` threading layer (libgomp) lets idle threads spin for a while at every
    barrier; when other processes want the cores the spinning threads take the time the
    working ones need. Measured on 2 cores shared with other jobs, 2 threads, the tracker at the
    default budget: 2.0-4.9 s per frame spinning vs 0.8-2.1 passive (load 4-7, same poses); a
    run started spinning in a quiet minute went from 1.0 to 4.7 s per frame when the load came
    back (the policy is fixed when the threads start, so it cannot follow the load). On an idle
    machine passive waiting costs a thread wake-up per parallel region (~100-150 regions per
    frame), not measured. Must run before numba starts its threads; ``OMP_WAIT_POLICY=ACTIVE``
    (or any value) set by the user is kept.
    """
    if "OMP_WAIT_POLICY" in os.environ:
        return None
    os.environ["OMP_WAIT_POLICY"] = "PASSIVE"
    return "PASSIVE"
