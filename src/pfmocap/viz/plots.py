"""Matplotlib plots (Agg backend: no display needed)."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def plot_error_per_frame(path, series: dict, title: str = "HumanEva error per frame",
                         lost_mm: float = 100.0) -> Path:
    """Plot error (mm) per frame for one or several named series and save a PNG.

    Parameters
    ----------
    series : dict
        name -> (frames (F,), errors_mm (F,)) or name -> (frames, mean (F,), std (F,)) for a band.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(9, 4.5), dpi=110)
    for name, data in series.items():
        frames = np.asarray(data[0])
        mean = np.asarray(data[1], dtype=float)
        (line,) = ax.plot(frames, mean, label=f"{name} (mean {np.nanmean(mean):.1f} mm)", lw=1.4)
        if len(data) > 2:
            std = np.asarray(data[2], dtype=float)
            ax.fill_between(frames, mean - std, mean + std, color=line.get_color(), alpha=0.15)
    ax.axhline(lost_mm, color="k", ls=":", lw=0.8, label=f"lost ({lost_mm:.0f} mm)")
    ax.set_xlabel("frame")
    ax.set_ylabel("mean joint error [mm]")
    ax.set_title(title)
    ax.set_ylim(bottom=0)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path)
    plt.close(fig)
    return path
