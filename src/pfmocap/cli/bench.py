"""``pfmocap bench``: benchmarks that print tables and ratios against a baseline timed in the same run."""

from __future__ import annotations

import click

from pfmocap.cli import LazyGroup

BENCHMARKS = {
    "likelihood": ("pfmocap.bench.likelihood:command", "Silhouette likelihood: reference vs naive vs fast path."),
    "strategies": ("pfmocap.bench.strategies:command", "Sampling strategies at equal evaluation budgets (paper Fig. 3)."),
    "batch": ("pfmocap.bench.batch:command", "pfmocap batch on W workers vs the same sessions tracked serially."),
    "memory": ("pfmocap.bench.memory:command", "Resident memory of a long tracking run (CSV + plot, growth per frame)."),
    "layers": ("pfmocap.bench.layers:command", "Observation layers (shape / static / appearance / full) on the kitchen presets."),
    "peers": ("pfmocap.bench.peers:command", "pfmocap vs 2D keypoints + triangulation (Pose2Sim's method) on synthetic sessions."),
}


@click.group(cls=LazyGroup, lazy=BENCHMARKS)
def bench() -> None:
    """Benchmarks (never timed assertions: the numbers are printed, medians quoted)."""


__all__ = ["bench"]
