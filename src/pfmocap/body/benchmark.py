"""Timing of the body model's batched paths: ``python -m pfmocap.body.benchmark [P]``.

Prints the best and median wall time of forward kinematics (numba kernel and the numpy
version) and of ``posed_vertices`` for P random in-limit poses, both skeleton variants.
"""

from __future__ import annotations

import sys
import time

import numpy as np

from pfmocap.body.kinematics import forward_kinematics, forward_kinematics_numpy
from pfmocap.body.shape import BodySize
from pfmocap.body.skeleton import make_skeleton
from pfmocap.body.surface import build_mesh, posed_vertices

__all__ = ["run"]


def _time(fn, args: tuple, repeats: int) -> tuple[float, float]:
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn(*args)
        ts.append(time.perf_counter() - t0)
    return float(np.min(ts)), float(np.median(ts))


def run(n_particles: int = 1000, repeats: int = 30, seed: int = 0) -> dict[str, tuple[float, float]]:
    """(best, median) seconds per call, keyed ``"<variant> <what>"``."""
    rng = np.random.default_rng(seed)
    size = BodySize.from_height(1.75)
    out = {}
    for variant in ("full", "reduced"):
        sk = make_skeleton(variant)
        mesh = build_mesh(sk, size)
        q = rng.uniform(sk.lower, sk.upper, (n_particles, sk.n_dofs))
        T = forward_kinematics(sk, size, q)  # compile / load the kernels first
        posed_vertices(mesh, T)
        out[f"{variant} fk"] = _time(forward_kinematics, (sk, size, q), repeats)
        out[f"{variant} fk_numpy"] = _time(forward_kinematics_numpy, (sk, size, q), max(3, repeats // 5))
        out[f"{variant} posed_vertices"] = _time(posed_vertices, (mesh, T), repeats)
    return out


def main(argv: list[str] | None = None) -> None:
    argv = sys.argv[1:] if argv is None else argv
    n = int(argv[0]) if argv else 1000
    for key, (best, med) in run(n).items():
        print(f"{key:28s} P={n}: best {best * 1e3:7.2f} ms  median {med * 1e3:7.2f} ms")


if __name__ == "__main__":
    main()
