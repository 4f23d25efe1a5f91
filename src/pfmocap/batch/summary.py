"""``OUT_ROOT/summary.csv`` and ``summary.md``: one row per session of a batch."""

from __future__ import annotations

import csv
import math
import os
from pathlib import Path

COLUMNS = ("session", "status", "frames", "tracked", "seconds", "cpu_seconds", "s_per_frame", "resumed_from",
           "attempts", "humaneva_mm", "offset_corrected_mm", "lost_frames", "error", "out")


def _cell(v) -> str:
    if v is None:
        return ""
    if isinstance(v, float):
        return "" if math.isnan(v) else f"{v:.4g}" if abs(v) < 1000 else f"{v:.1f}"
    return str(v)


def rows(reports) -> list[dict]:
    """Summary rows (strings) of :class:`pfmocap.batch.task.SessionReport` objects."""
    out = []
    for r in reports:
        out.append({"session": r.name, "status": r.status, "frames": r.frames, "tracked": r.tracked,
                    "seconds": r.seconds, "cpu_seconds": r.cpu_seconds, "s_per_frame": r.seconds_per_frame,
                    "resumed_from": r.resumed_from, "attempts": r.attempts, "humaneva_mm": r.humaneva_mm,
                    "offset_corrected_mm": r.offset_corrected_mm, "lost_frames": r.lost_frames,
                    "error": r.error, "out": r.out})
    return [{k: _cell(v) for k, v in row.items()} for row in out]


def _atomic_write(path: Path, text: str) -> None:
    tmp = path.with_name(path.name + f".{os.getpid()}.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def write_summary(out_root, reports) -> tuple[Path, Path]:
    """Write ``summary.csv`` and ``summary.md`` into ``out_root``; returns both paths."""
    import io

    out_root = Path(out_root)
    table = rows(reports)
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=COLUMNS, lineterminator="\n")
    w.writeheader()
    w.writerows(table)
    csv_path = out_root / "summary.csv"
    _atomic_write(csv_path, buf.getvalue())

    n_failed = sum(r.status == "failed" for r in reports)
    frames = sum(r.frames for r in reports)
    lines = ["# pfmocap batch summary", "",
             (f"{len(reports)} sessions: {sum(r.status == 'done' for r in reports)} tracked now, "
             f"{sum(r.status == 'skipped' for r in reports)} finished earlier (skipped), {n_failed} failed; "
             f"{frames} frames in all."), "",
             "| session | status | frames | s/frame | HumanEva mm | offset-corr. mm | lost frames | attempts |",
             "|---|---|---|---|---|---|---|---|"]
    for r, row in zip(reports, table):
        lines.append(f"| {row['session']} | {row['status']} | {row['frames']} | {row['s_per_frame'] or '-'} | "
                     f"{row['humaneva_mm'] or '-'} | {row['offset_corrected_mm'] or '-'} | "
                     f"{row['lost_frames'] or '-'} | {row['attempts']} |")
    if n_failed:
        lines += ["", "## Failed", ""]
        lines += [f"- **{r.name}**: {r.error} (log: `{Path(r.out) / 'track.log'}`)" for r in reports
                  if r.status == "failed"]
    lines += ["", ("s/frame: median over the frames tracked by the run that tracked them; lost: frames whose "
              "HumanEva error exceeds 100 mm (sessions with ground truth only). Per-session logs: "
              "`<session>/track.log`."), ""]
    md_path = out_root / "summary.md"
    _atomic_write(md_path, "\n".join(lines))
    return csv_path, md_path
