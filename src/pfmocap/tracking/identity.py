"""What produced an output folder, and whether a rerun into it may resume.

``OUT/run.toml`` records, beside the resolved config, the *identity* of the work: a digest
of each session input that changes the result (``session.toml``, ``calibration.toml``,
``init_joints.csv``, ``subject.toml``, ``occluders.toml``, the background plates and the
frame files of the tracked range: names and sizes, so a copied session still matches) and
the frame range. :func:`check_rerun` decides what a rerun with a new record may do:

- same identity and config: resume after the last saved frame; a range that starts inside
  the frames already written, or right after them, extends the output (frames are tracked in
  order from the last saved one, so no gap is possible); a range that ends before the last
  saved frame tracks nothing and keeps what is there;
- anything else (another session, other inputs, another config, a range that starts before
  the output's first frame or after a gap): refused with one line naming ``--restart``.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np

from pfmocap.errors import OutputError
from pfmocap.io.cache import file_samples

#: Session files whose bytes are part of the identity (absent files count as absent).
IDENTITY_FILES = ("session.toml", "calibration.toml", "init_joints.csv", "subject.toml", "occluders.toml")
RESTART = "use another output folder, or --restart to discard it"


def _digest_bytes(path: Path) -> str:
    try:
        return hashlib.sha256(path.read_bytes()).hexdigest()[:16]
    except FileNotFoundError:
        return "absent"
    except OSError as exc:
        raise OutputError(f"{path}: cannot read: {exc.strerror or exc}") from None


def _digest_files(paths) -> str:
    """Digest of the names, sizes and sampled bytes (head, middle, tail: 4 KiB each) of files.

    Not the modification times, so a copied session still matches; the sampled bytes catch a
    file rewritten to the same size (a session re-synthesized in place) at a few reads per file.
    """
    h = hashlib.sha256()
    for p in paths:
        p = Path(p)
        try:
            size, sample = file_samples(p)
            h.update(f"{p.parent.name}/{p.name}:{size}\n".encode())
            h.update(sample)
        except FileNotFoundError:
            h.update(f"{p.parent.name}/{p.name}:absent\n".encode())
        except OSError as exc:
            raise OutputError(f"{p}: cannot read: {exc.strerror or exc}") from None
    return h.hexdigest()[:16]


def run_identity(session, frames: tuple[int, int], masks: str = "segment") -> dict:
    """The identity of tracking ``session`` over ``frames = (start, stop)`` (stop exclusive).

    Returns a dict of short digests (strings) per input: see the module docstring.
    """
    root = Path(session.root)
    ident = {name.replace(".", "_"): _digest_bytes(root / name) for name in IDENTITY_FILES}
    a, b = int(frames[0]), int(frames[1])
    ident["frames"] = frame_digest(session, a, b)
    files = session.input_files() if hasattr(session, "input_files") else {"plates": []}
    ident["plates"] = _digest_files(files["plates"])
    if masks == "groundtruth":
        ident["gt_masks"] = _digest_files(root / "groundtruth" / "masks" / c / f"{f:06d}.png"
                                          for c in session.camera_names for f in range(a, b))
    return ident


def frame_digest(session, start: int, stop: int) -> str:
    """Digest of the frame files (names and sizes) of frames ``start..stop-1`` (or the videos)."""
    if session.source == "videos":
        return _digest_files(session.video_paths[c] for c in session.camera_names)
    return _digest_files(session.frame_path(c, f) for c in session.camera_names for f in range(start, stop))


def check_rerun(out_dir, old: dict, new: dict, last_done: int | None, session=None, masks: str = "segment"):
    """The frame range to record for a rerun, or an :class:`OutputError` naming ``--restart``.

    Parameters
    ----------
    out_dir : OUT (for the messages).
    old : the ``[pfmocap]`` table of the earlier run.toml (``frames``, ``identity``).
    new : this run's table (``frames``, ``identity``).
    last_done : the last frame of the saved state (None: no state).
    session : the session, to recompute the frame digest over the OLD range (a longer
        range has more frame files; the frames already tracked must be the same ones).

    Returns
    -------
    (start, stop) : the range the output holds after this run (stop exclusive).
    """
    out = Path(out_dir)
    o_ident, n_ident = old.get("identity"), dict(new["identity"])
    if not isinstance(o_ident, dict):
        raise OutputError(f"{out}: holds a run without an identity record (an older pfmocap?); {RESTART}")
    try:
        oa, ob = (int(v) for v in old["frames"])
    except (KeyError, TypeError, ValueError):
        raise OutputError(f"{out}: run.toml has no valid [pfmocap] frames; {RESTART}") from None
    na, nb = (int(v) for v in new["frames"])
    if session is not None and (oa, ob) != (na, nb):
        n_ident["frames"] = frame_digest(session, oa, ob)
        if masks == "groundtruth" and "gt_masks" in o_ident:
            n_ident["gt_masks"] = run_identity(session, (oa, ob), masks)["gt_masks"]
    changed = [k for k in sorted(set(o_ident) | set(n_ident)) if o_ident.get(k) != n_ident.get(k)]
    if changed:
        what = ", ".join(_LABELS.get(k, k) for k in changed)
        raise OutputError(f"{out}: holds a run of other inputs ({what} differ: another session, or the "
                          f"session changed); {RESTART}")
    if last_done is None:  # nothing tracked yet: any range of the same inputs starts afresh
        return (na, nb)
    if na < oa:
        raise OutputError(f"{out}: holds frames {oa}..{last_done}; --frames {na}:{nb} starts before them "
                          f"(a run is tracked forward from its first frame); {RESTART}")
    if na > last_done + 1:
        raise OutputError(f"{out}: holds frames {oa}..{last_done}; --frames {na}:{nb} would leave frames "
                          f"{last_done + 1}..{na - 1} out (use --frames {last_done + 1}:{nb} or {oa}:{nb}); "
                          f"{RESTART}")
    return (oa, max(nb, last_done + 1))


_LABELS = {"session_toml": "session.toml", "calibration_toml": "calibration.toml",
           "init_joints_csv": "init_joints.csv", "subject_toml": "subject.toml",
           "occluders_toml": "occluders.toml", "frames": "frame files", "plates": "background plates",
           "gt_masks": "ground-truth masks"}


def read_saved_frame(state_path: Path) -> int:
    """The frame of a state.npz; OutputError (naming --restart) when it is unreadable or truncated."""
    import zipfile

    try:
        with np.load(state_path) as st:
            return int(st["frame"])
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as exc:
        raise OutputError(f"{state_path}: unreadable particle state ({type(exc).__name__}: truncated or "
                          f"damaged?); {RESTART}") from None


__all__ = ["IDENTITY_FILES", "RESTART", "check_rerun", "frame_digest", "read_saved_frame", "run_identity"]
