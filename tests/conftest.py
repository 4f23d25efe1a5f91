"""Shared test fixtures: a tiny session folder built in tmp_path, and the shared data folder."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

SHARED_DATA = Path(__file__).resolve().parents[1] / ".." / "shared" / "data"

TINY_CAMERAS = ("c1", "c2")
TINY_SIZE = (32, 24)  # width, height
TINY_COUNT = 3

#: A track config TOML that runs in seconds (SIR, 60 evaluations, ground-truth masks, no
#: overlays): for tests of the run's outputs, not of its accuracy; append keys of [output].
FAST_TRACK_TOML = """strategy = "sir"
budget = 60
masks = "groundtruth"
[sir]
rounds = 2
[init]
passes = 1
[output]
overlays = false
"""


def calibration_text(names=TINY_CAMERAS, size=TINY_SIZE) -> str:
    """A hand-written anipose/Pose2Sim calibration.toml: cameras on a circle looking at the origin."""
    out = []
    for i, n in enumerate(names):
        out.append(
            f"[cam_{i}]\n"
            f'name = "{n}"\n'
            f"size = [{size[0]}, {size[1]}]\n"
            f"matrix = [[30.0, 0.0, {(size[0] - 1) / 2}], [0.0, 30.0, {(size[1] - 1) / 2}], [0.0, 0.0, 1.0]]\n"
            "distortions = [0.0, 0.0, 0.0, 0.0, 0.0]\n"
            f"rotation = [{1.2 + 0.1 * i}, {0.3 * i}, 0.1]\n"
            f"translation = [0.1, {0.2 * i}, 4.0]\n"
            "fisheye = false\n\n"
        )
    return "".join(out) + "[metadata]\n"


def tiny_frame(cam_index: int, frame: int, size=TINY_SIZE) -> np.ndarray:
    """A deterministic (H, W, 3) uint8 BGR test image whose mean level encodes camera and frame."""
    w, h = size
    img = np.empty((h, w, 3), np.uint8)
    img[:] = (40 + 60 * frame + 10 * cam_index) % 256
    img[h // 4: h // 2, w // 4: w // 2] = (200, 30, 90)
    return img


def make_tiny_session(root: Path, names=TINY_CAMERAS, count=TINY_COUNT, size=TINY_SIZE,
                      first: int = 0, fps: float = 25.0) -> Path:
    """Write a valid frames/ session: session.toml, calibration.toml and count PNGs per camera."""
    from pfmocap.io.session import write_frame_png, write_session_toml

    root = Path(root)
    write_session_toml(root, fps=fps, up="z", first=first, count=count)
    (root / "calibration.toml").write_text(calibration_text(names, size))
    for c, n in enumerate(names):
        for f in range(first, first + count):
            write_frame_png(root, n, f, tiny_frame(c, f, size))
    return root


@pytest.fixture
def tiny_session(tmp_path) -> Path:
    """Path of a valid 2-camera, 3-frame, 32x24 session folder (frames/ layout)."""
    return make_tiny_session(tmp_path / "session")


def shared_path(*parts: str) -> Path:
    """``../shared/data/<parts...>`` (a file or folder); skips the calling test when it is absent."""
    p = SHARED_DATA.joinpath(*parts)
    if not p.exists():
        pytest.skip(f"shared data {p} is absent")
    return p


@pytest.fixture
def shared_data() -> Path:
    """The read-only shared data folder (``../shared/data``); skips when absent."""
    if not SHARED_DATA.is_dir():
        pytest.skip(f"shared data folder {SHARED_DATA} is absent")
    return SHARED_DATA.resolve()


def run_cli(*args, **kw):
    """Run ``pfmocap ARGS`` in-process (click's CliRunner); arguments are str()-ed."""
    from click.testing import CliRunner

    from pfmocap.cli import main

    return CliRunner().invoke(main, [str(a) for a in args], **kw)


def expect(res, code: int, *snippets: str) -> str:
    """Exit ``code``, every snippet in the output, no traceback, no escaped exception."""
    out = res.output
    assert res.exit_code == code, f"exit {res.exit_code}, expected {code}:\n{out}"
    for s in snippets:
        assert s in out, f"{s!r} not in:\n{out}"
    assert "Traceback" not in out
    assert res.exception is None or isinstance(res.exception, SystemExit), repr(res.exception)
    return out

