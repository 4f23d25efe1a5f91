"""Thread count for numba kernels, taken from the environment.

``PFMOCAP_THREADS`` (or numba's own ``NUMBA_NUM_THREADS``) sets how many threads the
parallel kernels use; the default is every core numba sees. :func:`default_wait_policy` (run
when ``pfmocap`` is imported) limits how long idle OpenMP threads spin before they sleep.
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
    """A short spin at libgomp's barriers (``GOMP_SPINCOUNT=10000``, ``OMP_WAIT_POLICY`` left unset)
    unless the user chose a policy or a spin count; returns what was set, or None.

    numba's ``omp`` threading layer (libgomp) lets idle threads spin for a while at every
    barrier (300,000 iterations by default); when other processes want the cores the spinning
    threads take the time the working ones need: 2.0-4.9 s per frame spinning vs 0.8-2.1 passive
    (2 cores shared with other jobs, 2 threads, the tracker at the default budget, load 4-7, same
    poses), and a run started spinning in a quiet minute went from 1.0 to 4.7 s per frame when
    the load came back. Passive waiting (no spin) costs a thread wake-up per parallel region.
    A short spin measured best of both (humaneva-walk frames 1-7, 2 threads, same poses): on the
    nearly idle machine 0.514 s per frame (median of 11 alternated rounds) vs 0.535 passive (faster
    in 9 of 11 paired rounds), and under load 5-7 as fast or faster in 4 of 5 pairs (+9 % in one); ``ACTIVE``
    0.507 and libgomp's default 0.495 idle but 2-4x slower under load. Must run before numba starts
    its threads; an ``OMP_WAIT_POLICY`` (e.g. ``PASSIVE``, ``ACTIVE``) or ``GOMP_SPINCOUNT`` set by
    the user is kept.
    """
    if "OMP_WAIT_POLICY" in os.environ or "GOMP_SPINCOUNT" in os.environ:
        return None
    os.environ["GOMP_SPINCOUNT"] = "10000"
    return "GOMP_SPINCOUNT=10000"
