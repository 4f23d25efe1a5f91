"""An output folder knows what produced it (issue 12): a rerun resumes only the same work,
extends a range without a gap, and otherwise refuses with one line naming ``--restart`` and
changes nothing in OUT; an interrupted run (SIGINT, SIGKILL) resumes byte-identically.

Runs go through the command line (click's CliRunner, in-process; the interruption tests in a
subprocess) on a 5-frame synthetic session with ground-truth masks and a tiny sampler (``sir``:
one evaluation per layer; resuming does not depend on the strategy).
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import FAST_TRACK_TOML, expect
from conftest import run_cli as run

#: The files of OUT whose bytes a resumed run must reproduce (diagnostics.csv holds timings).
SAME = ("joints.csv", "pose.csv", "motion.bvh", "joints.trc", "run.toml", "state.npz")




def snapshot(out: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(out.iterdir()) if p.is_file() and p.name != "track.log"}


def same_outputs(a: Path, b: Path, skip=()) -> None:
    for name in set(SAME) - set(skip):
        assert (a / name).read_bytes() == (b / name).read_bytes(), name


@pytest.fixture(scope="module")
def base(tmp_path_factory) -> dict:
    """Two sessions (seeds 1 and 2), the fast config, an OUT of frames 0:2 and one of 0:5."""
    from pfmocap.synth import generate, preset

    root = tmp_path_factory.mktemp("resume")
    s1, s2 = root / "s1", root / "s2"
    generate(s1, preset("test", frames=5, seed=1))
    generate(s2, preset("test", frames=5, seed=2))
    cfg = root / "fast.toml"
    cfg.write_text(FAST_TRACK_TOML)
    part, full = root / "part", root / "full"
    expect(run("track", s1, "-o", part, "--config", cfg, "--frames", "0:2", "--no-progress"), 0)
    expect(run("track", s1, "-o", full, "--config", cfg, "--no-progress"), 0)
    return {"s1": s1, "s2": s2, "cfg": cfg, "part": part, "full": full}


@pytest.fixture
def part(base, tmp_path) -> Path:
    """A private copy of the OUT holding frames 0:2 of s1."""
    dst = tmp_path / "out"
    shutil.copytree(base["part"], dst)
    return dst


def track(base, session, out, *extra):
    return run("track", session, "-o", out, "--config", base["cfg"], "--no-progress", *extra)


# ---- refusals: one line naming why and --restart, OUT untouched -----------------------------

def test_another_session_is_refused_and_out_is_untouched(base, part):
    before = snapshot(part)
    expect(track(base, base["s2"], part), 1, "holds a run of other inputs", "calibration.toml",
           "frame files", "--restart")
    assert snapshot(part) == before


def _edit_init(s: Path):
    t = (s / "init_joints.csv").read_text().splitlines()
    head, row = t[0], t[1].split(",")
    row[1] = f"{float(row[1]) + 0.05:.6f}"
    (s / "init_joints.csv").write_text("\n".join([head, ",".join(row), *t[2:]]) + "\n")


def _edit_calibration(s: Path):
    p = s / "calibration.toml"
    p.write_text(p.read_text() + "\n# edited\n")


def _rewrite_frame(s: Path):
    cam = min((s / "frames").iterdir())
    shutil.copy(cam / "000000.png", cam / "000001.png")  # same name, other content (a re-synthesis)


def _rewrite_plate(s: Path):
    import cv2

    plate = min((s / "background").rglob("*.png"))
    img = cv2.imread(str(plate))
    cv2.imwrite(str(plate), 255 - img)


@pytest.mark.parametrize("change, named", [
    (_edit_init, "init_joints.csv"),
    (_edit_calibration, "calibration.toml"),
    (_rewrite_frame, "frame files"),
    (_rewrite_plate, "background plates"),
    (lambda s: (s / "subject.toml").write_text((s / "subject.toml").read_text() + "\n# edited\n"), "subject.toml"),
], ids=["init-joints", "calibration", "frame-file", "plate", "subject"])
def test_a_changed_input_is_named(base, part, tmp_path, change, named):
    s = tmp_path / "s"
    shutil.copytree(base["s1"], s)
    change(s)
    before = snapshot(part)
    expect(track(base, s, part), 1, "holds a run of other inputs", named, "--restart")
    assert snapshot(part) == before


def test_a_copied_session_resumes(base, part, tmp_path):
    """The identity is the inputs' content, not the session's path."""
    s = tmp_path / "copy"
    shutil.copytree(base["s1"], s)
    expect(track(base, s, part), 0, "resumed at frame 2")
    same_outputs(part, base["full"], skip=("run.toml",))  # it names the session's (other) path


def test_another_configuration_is_refused_naming_the_key(base, part):
    before = snapshot(part)
    expect(track(base, base["s1"], part, "--budget", 62), 1, "different configuration",
           "budget 60 -> 62", "--restart")
    assert snapshot(part) == before


def test_a_gap_is_refused(base, part):
    before = snapshot(part)
    expect(track(base, base["s1"], part, "--frames", "3:5"), 1, "would leave frames 2..2 out", "--restart")
    assert snapshot(part) == before


def test_a_start_before_the_output_is_refused(base, tmp_path):
    out = tmp_path / "o"
    expect(track(base, base["s1"], out, "--frames", "1:3"), 0)
    before = snapshot(out)
    expect(track(base, base["s1"], out, "--frames", "0:3"), 1, "starts before them", "--restart")
    assert snapshot(out) == before


def test_a_truncated_state_is_refused_and_restart_starts_afresh(base, part):
    state = part / "state.npz"
    state.write_bytes(state.read_bytes()[:100])
    expect(track(base, base["s1"], part), 1, "state.npz: unreadable particle state", "--restart")
    expect(track(base, base["s1"], part, "--restart"), 0)
    same_outputs(part, base["full"])


def test_rows_without_run_toml_are_refused(base, part):
    (part / "run.toml").unlink()
    expect(track(base, base["s1"], part), 1, "without its run.toml", "--restart")


def test_a_second_run_into_a_locked_output_is_refused(base, part):
    from pfmocap.tracking.config import TrackConfig
    from pfmocap.tracking.output import OutputFolder

    held = OutputFolder(part, TrackConfig(), {})
    held._acquire_lock()
    log_before = (part / "track.log").read_bytes()
    try:
        expect(track(base, base["s1"], part), 1, "another pfmocap run is writing")
        assert (part / "track.log").read_bytes() == log_before  # the refused run wrote nothing there
    finally:
        held.close()
    expect(track(base, base["s1"], part), 0)
    log = (part / "track.log").read_text()
    assert len(log) > len(log_before) and "resuming" in log[len(log_before):]


def test_rows_after_the_saved_state_are_dropped_byte_for_byte(base, part):
    """Killed between a frame's rows and its state (or mid-row): the rerun equals one run."""
    for name in ("joints.csv", "pose.csv", "diagnostics.csv"):
        extra = (base["full"] / name).read_bytes().splitlines(keepends=True)[3]  # frame 2's row
        with open(part / name, "ab") as fh:
            fh.write(extra + extra[: len(extra) // 2])  # a whole row, then a cut one
    expect(track(base, base["s1"], part), 0, "resumed at frame 2")
    same_outputs(part, base["full"])


# ---- the same work resumes / extends without a gap -----------------------------------------

@pytest.mark.parametrize("frames", [None, "0:5", "2:5", "1:5"], ids=["all", "same-start", "right-after", "overlap"])
def test_extending_the_range_equals_one_run(base, part, frames):
    extra = () if frames is None else ("--frames", frames)
    expect(track(base, base["s1"], part, *extra), 0, "resumed at frame 2")
    same_outputs(part, base["full"])


def test_a_range_inside_the_output_tracks_nothing_and_keeps_it(base, part):
    before = snapshot(part)
    expect(track(base, base["s1"], part, "--frames", "0:1"), 0, "nothing left to track", "frames 0..1")
    after = snapshot(part)
    for name in ("joints.csv", "pose.csv", "state.npz"):
        assert after[name] == before[name]


def test_restart_discards_other_work(base, part):
    expect(track(base, base["s2"], part, "--restart"), 0)
    from pfmocap._config import load_toml

    assert load_toml(part / "run.toml")["pfmocap"]["session"] == str(base["s2"].resolve())


# ---- caches: --cache DIR for a session whose own cache cannot be written -------------------

def test_cache_dir_serves_a_session_that_cannot_hold_its_cache(base, tmp_path):
    s = tmp_path / "s"
    shutil.copytree(base["s1"], s)
    shutil.rmtree(s / "cache", ignore_errors=True)
    (s / "cache").write_text("in the way")  # like a read-only session (the tests run as root)
    out = tmp_path / "o"
    no_cache = track(base, s, out, "--frames", "0:1", "--masks", "segment")
    assert no_cache.exit_code == 1 and "--cache" in no_cache.output and "Traceback" not in no_cache.output
    expect(track(base, s, out, "--frames", "0:1", "--masks", "segment", "--cache", tmp_path / "c"), 0)
    assert any((tmp_path / "c" / "masks").rglob("000000.png"))


# ---- interruptions: SIGINT and SIGKILL resume byte-identically -----------------------------

def _rows(path: Path) -> int:
    try:
        return max(0, len(path.read_text().splitlines()) - 1)
    except FileNotFoundError:
        return 0


@pytest.mark.slow
@pytest.mark.parametrize("sig, code", [(signal.SIGINT, 130), (signal.SIGKILL, -signal.SIGKILL)],
                         ids=["SIGINT", "SIGKILL"])
def test_an_interrupted_run_resumes_byte_identically(base, tmp_path, sig, code):
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1] / "src")}
    # A frame of the tiny sampler takes milliseconds: on a loaded machine the run may finish
    # between the poll that sees 2 rows and the signal. That is a race of the harness, not a
    # resume failure, so such a try is repeated (with a fresh OUT) a few times.
    for attempt in range(6):
        out = tmp_path / f"o{attempt}"
        cmd = [sys.executable, "-m", "pfmocap", "track", str(base["s1"]), "-o", str(out), "--config",
               str(base["cfg"]), "--no-progress"]
        # SIGINT as Ctrl-C delivers it: a child inherits an ignored SIGINT (a test before this one,
        # e.g. Ray's, may leave it ignored in pytest), and Python then installs no handler.
        held = signal.signal(signal.SIGINT, signal.default_int_handler)  # exec resets a handler, not an ignore
        try:
            proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        finally:
            signal.signal(signal.SIGINT, held)
        deadline = time.monotonic() + 300
        while _rows(out / "joints.csv") < 2 and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.005)
        proc.send_signal(sig)
        _, err = proc.communicate(timeout=120)
        if not (proc.returncode == 0 and _rows(out / "joints.csv") == 5):
            break
    assert proc.returncode == code, err
    assert "Traceback" not in err
    if sig == signal.SIGINT:
        assert "interrupted" in err
    done = _rows(out / "joints.csv")
    assert 2 <= done < 5
    expect(track(base, base["s1"], out), 0, "resumed at frame")
    same_outputs(out, base["full"])
    assert np.array_equal(np.load(out / "state.npz")["poses"], np.load(base["full"] / "state.npz")["poses"])
