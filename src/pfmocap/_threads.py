"""Thread count for numba kernels, taken from the environment.

``PFMOCAP_THREADS`` (or numba's own ``NUMBA_NUM_THREADS``) sets how many threads the
parallel kernels use; the default is every core numba sees. :func:`default_wait_policy` (run
when ``pfmocap`` is imported) makes idle OpenMP threads sleep instead of spin on a machine
that is already busy.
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


def default_wait_policy(load: float | None = None, cores: int | None = None) -> str | None:
    """``OMP_WAIT_POLICY=PASSIVE`` when the machine is oversubscribed and the user chose none.

    numba's ``omp`` threading layer (libgomp) lets idle threads spin for a while at every
    barrier; when other processes want the cores (1-minute load average ``load`` >= ``cores``)
    the spinning threads take the time the working ones need. Measured on 2 cores at load 4-6,
    2 threads, a replayed tracked frame: 1.0-4.4 s with spinning, 0.9-1.2 s passive. On an
    idle machine nothing changes (libgomp's default). Must run before numba starts its threads;
    an ``OMP_WAIT_POLICY`` already set is kept. Returns the policy set, or None.
    """
    if "OMP_WAIT_POLICY" in os.environ:
        return None
    if load is None:
        try:
            load = os.getloadavg()[0]
        except OSError:
            return None
    if cores is None:
        cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    if load < cores:
        return None
    os.environ["OMP_WAIT_POLICY"] = "PASSIVE"
    return "PASSIVE"
