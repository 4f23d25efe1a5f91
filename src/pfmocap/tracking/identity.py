"""What produced an output folder, and whether a rerun into it may resume.

``OUT/run.toml`` records, beside the resolved config, the *identity* of the work: a digest
of each session input that changes the result (``session.toml``, ``calibration.toml``,
``init_joints.csv``, ``subject.toml``, ``occluders.toml``, the background plates and the
frame files of the tracked range: names and sizes, so a copied session still matches) and
the frame range. :func:`check_rerun` decides what a rerun with a new record may do:

- same identity and config, same first frame: resume; a larger stop extends the range
  (frames are tracked in order from the last saved one, so no gap is possible);
- anything else (another session, other inputs, another config, another first frame, a
  stop that would drop frames already written): refused with one line naming ``--restart``.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np

from pfmocap.errors import OutputError

#: Session files whose bytes are part of the identity (absent files count as absent).
IDENTITY_FILES = ("session.toml", "calibration.toml", "init_joints.csv", "subject.toml", "occluders.toml")
_RESTART = "use another output folder, or --restart to discard it"


def _digest_bytes(path: Path) -> str:
    try:
        return hashlib.sha256(path.read_bytes()).hexdigest()[:16]
    except FileNotFoundError:
        return "absent"
    except OSError as exc:
        raise OutputError(f"{path}: cannot read: {exc.strerror or exc}") from None


def _digest_sizes(paths) -> str:
    h = hashlib.sha256()
    for p in paths:
        p = Path(p)
        try:
            size = p.stat().st_size
        except FileNotFoundError:
            size = -1
        h.update(f"{p.parent.name}/{p.name}:{size}\n".encode())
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
    ident["plates"] = _digest_sizes(files["plates"])
    if masks == "groundtruth":
        ident["gt_masks"] = _digest_sizes(root / "groundtruth" / "masks" / c / f"{f:06d}.png"
                                          for c in session.camera_names for f in range(a, b))
    return ident


def frame_digest(session, start: int, stop: int) -> str:
    """Digest of the frame files (names and sizes) of frames ``start..stop-1`` (or the videos)."""
    if session.source == "videos":
        return _digest_sizes(session.video_paths[c] for c in session.camera_names)
    return _digest_sizes(session.frame_path(c, f) for c in session.camera_names for f in range(start, stop))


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
    (start, stop) : the range the output holds after this run.
    """
    out = Path(out_dir)
    o_ident, n_ident = old.get("identity"), dict(new["identity"])
    if not isinstance(o_ident, dict):
        raise OutputError(f"{out}: holds a run without an identity record (an older pfmocap?); {_RESTART}")
    try:
        oa, ob = (int(v) for v in old["frames"])
    except (KeyError, TypeError, ValueError):
        raise OutputError(f"{out}: run.toml has no valid [pfmocap] frames; {_RESTART}") from None
    na, nb = (int(v) for v in new["frames"])
    if session is not None and (oa, ob) != (na, nb):
        n_ident["frames"] = frame_digest(session, oa, ob)
        if masks == "groundtruth" and "gt_masks" in o_ident:
            n_ident["gt_masks"] = run_identity(session, (oa, ob), masks)["gt_masks"]
    changed = [k for k in sorted(set(o_ident) | set(n_ident)) if o_ident.get(k) != n_ident.get(k)]
    if changed:
        what = ", ".join(_LABELS.get(k, k) for k in changed)
        raise OutputError(f"{out}: holds a run of other inputs ({what} differ: another session, or the "
                          f"session changed); {_RESTART}")
    if na != oa:
        raise OutputError(f"{out}: holds a run that starts at frame {oa}; --frames {na}:{nb} would leave a gap or "
                          f"a second start (resume with --frames {oa}:{max(nb, ob)}); {_RESTART}")
    if last_done is not None and nb <= last_done:
        raise OutputError(f"{out}: already holds frames {oa}..{last_done}; --frames {na}:{nb} would drop the "
                          f"frames from {nb} on (use --frames {oa}:{max(ob, last_done + 1)}); {_RESTART}")
    return (oa, max(nb, last_done + 1 if last_done is not None else nb))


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
                          f"damaged?); {_RESTART}") from None


__all__ = ["IDENTITY_FILES", "check_rerun", "frame_digest", "read_saved_frame", "run_identity"]
