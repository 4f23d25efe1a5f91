"""Reading the text files of a session (private to :mod:`pfmocap.io`)."""

from __future__ import annotations

from pathlib import Path

from pfmocap.errors import SessionError


def read_text(path: Path) -> str:
    """The text of ``path``; a missing or unreadable file is a :class:`SessionError` naming it."""
    try:
        return path.read_text()
    except FileNotFoundError:
        raise SessionError("file not found", path) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise SessionError(f"cannot read: {exc}", path) from None
