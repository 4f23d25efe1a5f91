"""Caches that know what they hold: a manifest of the inputs a cache folder was computed from.

A cache folder (``SESSION/cache/masks``, ``SESSION/cache/person``, or the same under
``--cache DIR``) holds a ``manifest.json`` written by :func:`open_cache`: the cache ``kind``,
a code/model ``version``, the resolved ``config`` (a dict) and a fingerprint of every input
file (:func:`file_fingerprint`: its size and a digest of sampled bytes, head, middle and tail,
not its path or modification time, so a touched, re-extracted or copied file with the same bytes
still matches; or a hash of all its bytes). Opening the cache again with a :class:`CacheKey`
built from the current inputs compares the two:

- same key: the entries in the folder are valid and are reused;
- a different key: ``on_stale="rebuild"`` deletes the entries (files matching ``entries``)
  and writes the new manifest; ``on_stale="refuse"`` raises :class:`CacheError` naming what
  changed (which config key, which input file) so the user can decide.

Which folder: a cache root shared by several sessions (``--cache DIR``) holds one folder per
input *source* (:func:`source_slot`: a digest of the inputs' resolved real paths, e.g. the
videos a session links to), so two sessions never share (and never rebuild) each other's
folder, while a session re-imported from the same videos (links to the same files) finds its
cache again; a copied session is another source (recomputed once).

A folder with entries but no manifest (written before manifests existed) is stale. Files
that do not match ``entries`` are never deleted, so pointing ``--cache`` at a folder that
holds other files loses nothing. Usage::

    key = CacheKey.build("masks", version="segment-1", config=to_dict(cfg),
                         files={"frames": frame_paths, "plates": plate_paths}, root=session.root)
    folder = open_cache(session.cache_path("masks") / source_slot(frame_paths), key)  # rebuilds when stale
    # ... read / write entries under folder ...
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import logging
import os
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pfmocap.errors import CacheError

log = logging.getLogger(__name__)

MANIFEST = "manifest.json"
_FORMAT = 1


def _jsonable(v: Any) -> Any:
    if dataclasses.is_dataclass(v) and not isinstance(v, type):
        return {f.name: _jsonable(getattr(v, f.name)) for f in dataclasses.fields(v)}
    if isinstance(v, Mapping):
        return {str(k): _jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_jsonable(x) for x in v]
    if isinstance(v, Path):
        return str(v)
    if hasattr(v, "item") and callable(v.item):  # numpy scalars
        return v.item()
    return v


#: Bytes read at each of a file's head, middle and tail for its fingerprint.
SAMPLE_BYTES = 4096


def file_samples(path: str | Path) -> tuple[int, bytes]:
    """``(size, sampled bytes)`` of a file: :data:`SAMPLE_BYTES` at its head, middle and tail
    (the whole file when it is small). Raises ``OSError`` (``FileNotFoundError`` when absent).

    The identity of an input file in pfmocap (caches, ``run.toml``'s identity): a rewrite to
    the same size is caught wherever the format puts a checksum or an index at the ends (a PNG's
    CRCs and zlib checksum, an mp4's sample table), at three reads per file.
    """
    p = Path(path)
    size = p.stat().st_size
    out = []
    with open(p, "rb") as fh:
        for at in sorted({0, max(0, size // 2 - SAMPLE_BYTES // 2), max(0, size - SAMPLE_BYTES)}):
            fh.seek(at)
            out.append(fh.read(SAMPLE_BYTES))
    return size, b"".join(out)


def file_fingerprint(path: str | Path, content: bool = False) -> str:
    """``"size:<digest of the sampled bytes>"`` of a file (:func:`file_samples`; or
    ``"sha256:<hex>"`` of all its bytes); ``"missing"`` if absent. Independent of the file's
    path and modification time."""
    p = Path(path)
    try:
        if content:
            h = hashlib.sha256()
            with open(p, "rb") as fh:
                for block in iter(lambda: fh.read(1 << 20), b""):
                    h.update(block)
            return "sha256:" + h.hexdigest()
        size, sample = file_samples(p)
    except FileNotFoundError:
        return "missing"
    except OSError as exc:
        raise CacheError(f"{p}: cannot read: {exc.strerror or exc}") from None
    return f"{size}:{hashlib.sha256(sample).hexdigest()[:16]}"


def source_slot(paths: Iterable[str | Path], extra: Any = None) -> str:
    """Folder name (12 hex digits) of a cache of the inputs ``paths``: a digest of their resolved
    real paths (symbolic links followed) and ``extra`` (e.g. a frame range).

    Not their contents: a source edited in place keeps its folder, whose manifest then says
    what changed (rebuilt or refused by :func:`open_cache`).
    """
    h = hashlib.sha256()
    for p in paths:
        h.update(os.path.realpath(p).encode("utf-8", "surrogateescape") + b"\n")
    if extra is not None:
        h.update(json.dumps(_jsonable(extra), sort_keys=True).encode())
    return h.hexdigest()[:12]


@dataclass(frozen=True)
class CacheKey:
    """What a cache is computed from.

    Attributes
    ----------
    kind : what the cache holds ("masks", "person", ...).
    version : code / model version of the producer; bump it when the output changes.
    config : the resolved configuration (plain dict; dataclasses are converted).
    files : group name -> {relative path: fingerprint} of every input file.
    """

    kind: str
    version: str
    config: dict = field(default_factory=dict)
    files: dict = field(default_factory=dict)

    @classmethod
    def build(cls, kind: str, version: str, config: Any = None,
              files: Mapping[str, Iterable[str | Path]] | None = None, root: str | Path | None = None,
              content: bool = False) -> CacheKey:
        """Fingerprint ``files`` (paths relative to ``root`` in the manifest) into a key."""
        base = None if root is None else Path(root)
        groups = {}
        for group, paths in (files or {}).items():
            entries = {}
            for p in paths:
                p = Path(p)
                name = str(p.relative_to(base)) if base is not None and p.is_relative_to(base) else str(p)
                entries[name] = file_fingerprint(p, content)
            groups[str(group)] = entries
        cfg = _jsonable(config) if config is not None else {}
        return cls(str(kind), str(version), cfg, groups)

    def as_dict(self) -> dict:
        return {"format": _FORMAT, "kind": self.kind, "version": self.version, "config": self.config,
                "files": self.files}

    @property
    def digest(self) -> str:
        """sha256 over the whole key (stable: sorted keys)."""
        return hashlib.sha256(json.dumps(self.as_dict(), sort_keys=True).encode()).hexdigest()

    def differences(self, old: Mapping) -> list[str]:
        """Human-readable differences of this key from a manifest dict ``old`` (empty: same)."""
        out: list[str] = []
        if old.get("format") != _FORMAT or old.get("kind") != self.kind:
            return [f"it holds {old.get('kind')!r} (format {old.get('format')}), not {self.kind!r}"]
        if old.get("version") != self.version:
            out.append(f"version {old.get('version')!r} -> {self.version!r}")
        out += _dict_diff("config", old.get("config", {}), self.config)
        old_files = old.get("files", {})
        for group in sorted(set(old_files) | set(self.files)):
            a, b = old_files.get(group, {}), self.files.get(group, {})
            changed = sorted(k for k in set(a) & set(b) if a[k] != b[k])
            added = sorted(set(b) - set(a))
            gone = sorted(set(a) - set(b))
            for what, names in (("changed", changed), ("new", added), ("removed", gone)):
                if names:
                    more = f" and {len(names) - 1} more" if len(names) > 1 else ""
                    out.append(f"{group}: {what} {names[0]}{more}")
        return out


def _dict_diff(where: str, a: Any, b: Any) -> list[str]:
    if isinstance(a, dict) and isinstance(b, dict):
        out = []
        for k in sorted(set(a) | set(b)):
            if k not in a:
                out.append(f"{where}.{k} new ({b[k]!r})")
            elif k not in b:
                out.append(f"{where}.{k} removed")
            else:
                out += _dict_diff(f"{where}.{k}", a[k], b[k])
        return out
    return [] if a == b else [f"{where} {a!r} -> {b!r}"]


def read_manifest(folder: str | Path) -> dict | None:
    """The manifest dict of a cache folder, or None when it has none (or an unreadable one)."""
    p = Path(folder) / MANIFEST
    try:
        return json.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        return None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        log.warning("%s: unreadable cache manifest (%s): the cache counts as stale", p, exc)
        return None


def write_manifest(folder: str | Path, key: CacheKey) -> Path:
    """Write ``folder/manifest.json`` atomically (creating the folder)."""
    folder = Path(folder)
    p = folder / MANIFEST
    try:
        folder.mkdir(parents=True, exist_ok=True)
        tmp = p.with_name(f".{MANIFEST}.{os.getpid()}.tmp")
        tmp.write_text(json.dumps(key.as_dict(), indent=1, sort_keys=True), encoding="utf-8")
        os.replace(tmp, p)
    except OSError as exc:
        raise CacheError(f"{folder}: cannot write the cache ({exc.strerror or exc}); "
                         "a read-only session needs --cache DIR") from None
    return p


def _entries(folder: Path, patterns: Iterable[str]) -> list[Path]:
    out: list[Path] = []
    for pat in patterns:
        out += [p for p in folder.glob(pat) if p.is_file()]
    return sorted(set(out))


def open_cache(folder: str | Path, key: CacheKey, on_stale: str = "rebuild",
               entries: Iterable[str] = ("*/[0-9]*.png",), write: bool = True) -> Path:
    """Make ``folder`` a cache of ``key``: valid entries are kept, stale ones rebuilt or refused.

    Parameters
    ----------
    folder : the cache folder (created when missing and ``write``).
    key : what the entries must have been computed from.
    on_stale : ``"rebuild"`` (delete the stale entries, log one warning naming why) or
        ``"refuse"`` (raise :class:`CacheError` naming why).
    entries : glob patterns (relative to ``folder``) of the cache's entry files: only these
        are deleted on a rebuild.
    write : write the manifest (False: only check, e.g. for a dry run).

    Returns
    -------
    The folder (a Path).
    """
    if on_stale not in ("rebuild", "refuse"):
        raise ValueError(f"on_stale must be 'rebuild' or 'refuse', got {on_stale!r}")
    folder = Path(folder)
    if folder.exists() and not folder.is_dir():
        raise CacheError(f"{folder}: is a file, not a cache folder")
    old = read_manifest(folder)
    if old is not None:
        why = key.differences(old)
        if not why:
            return folder
    else:
        why = ["no manifest (written by an older pfmocap?)"]
    stale = _entries(folder, entries) if folder.is_dir() else []
    if stale:
        reason = "; ".join(why[:3]) + (f"; ... ({len(why)} differences)" if len(why) > 3 else "")
        if on_stale == "refuse":
            raise CacheError(f"{folder}: stale {key.kind} cache ({reason}); delete it or recompute "
                             "(e.g. `pfmocap segment --force`)")
        log.warning("%s: stale %s cache (%s): recomputing %d entries", folder, key.kind, reason, len(stale))
        try:
            for p in stale:
                p.unlink()
        except OSError as exc:
            raise CacheError(f"{folder}: cannot clear the stale cache ({exc.strerror or exc}); "
                             "a read-only session needs --cache DIR") from None
    if write:
        write_manifest(folder, key)
    return folder


__all__ = ["MANIFEST", "SAMPLE_BYTES", "CacheError", "CacheKey", "file_fingerprint", "file_samples", "open_cache",
           "read_manifest", "source_slot", "write_manifest"]
