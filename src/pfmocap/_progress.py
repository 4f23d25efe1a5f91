"""Progress bars that do not flood redirected logs.

:func:`progress_bar` is ``tqdm`` drawn only when stderr is a terminal: a run whose stderr goes
to a file or a pipe (batch jobs, ``2> log``) shows no bar at all; ``PFMOCAP_PROGRESS=1``
forces the bar, ``PFMOCAP_PROGRESS=0`` hides it everywhere.
"""

from __future__ import annotations

import os
import sys


def show_progress(requested: bool = True) -> bool:
    """True when a bar should be drawn: requested, and stderr is a TTY (or PFMOCAP_PROGRESS=1)."""
    env = os.environ.get("PFMOCAP_PROGRESS", "")
    if env == "0" or not requested:
        return False
    if env == "1":
        return True
    try:
        return bool(sys.stderr.isatty())
    except (AttributeError, ValueError):  # closed or replaced stderr
        return False


def progress_bar(iterable=None, requested: bool = True, **kwargs):
    """``tqdm(iterable, **kwargs)``, disabled unless :func:`show_progress` (``requested``)."""
    from tqdm import tqdm

    kwargs.setdefault("dynamic_ncols", True)
    return tqdm(iterable, disable=not show_progress(requested), **kwargs)
