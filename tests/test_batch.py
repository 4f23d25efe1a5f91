"""pfmocap batch: session discovery, reports and summary, and (on a small local Ray) outputs equal
to serial `pfmocap track` runs, a killed worker retried and resumed, failures, skip and resume."""

from __future__ import annotations

import csv
import math
import os
import shutil
import signal

import numpy as np
import pytest
from click.testing import CliRunner
from conftest import make_tiny_session

from pfmocap.batch import (
    BatchItem,
    BatchOptions,
    SessionReport,
    find_sessions,
    frame_count,
    write_summary,
)
from pfmocap.batch.task import finished_report, read_status, track_session
from pfmocap.cli import main
from pfmocap.errors import ConfigError, SessionError
from pfmocap.tracking import TrackConfig

# the Ray tests: four small synthetic sessions, a budget that keeps each frame well under a second
N_SESSIONS, N_FRAMES = 4, 6
CONFIG_TOML = """budget = 80
masks = "groundtruth"
[init]
passes = 1
[output]
overlays = false
"""
COMPARED = ("joints.csv", "pose.csv", "motion.bvh", "joints.trc", "run.toml")


# ----------------------------------------------------------------------------- without Ray
def test_find_sessions_expands_folders_in_order(tmp_path):
    for name in ("b", "a", ".hidden", "_sessions"):
        make_tiny_session(tmp_path / "root" / name)
    (tmp_path / "root" / "notes").mkdir()  # no session.toml: not a session
    single = make_tiny_session(tmp_path / "single")
    items = find_sessions([single, tmp_path / "root"])
    assert [i.name for i in items] == ["single", "a", "b"]
    assert all(i.session.is_absolute() and (i.session / "session.toml").is_file() for i in items)


def test_find_sessions_refuses_clashes_and_empty_folders(tmp_path):
    make_tiny_session(tmp_path / "x" / "s")
    make_tiny_session(tmp_path / "y" / "s")
    with pytest.raises(ConfigError, match="two sessions named 's'"):
        find_sessions([tmp_path / "x", tmp_path / "y"])
    with pytest.raises(ConfigError, match="given twice"):
        find_sessions([tmp_path / "x" / "s", tmp_path / "x"])
    (tmp_path / "empty").mkdir()
    with pytest.raises(SessionError, match="holds no session.toml"):
        find_sessions([tmp_path / "empty"])
    with pytest.raises(SessionError, match="not a folder"):
        find_sessions([tmp_path / "missing"])


def test_a_pose2sim_project_is_imported_once_then_reused(tmp_path):
    from conftest import shared_path

    demo = shared_path("pose2sim_demo")
    items = find_sessions([demo], import_root=tmp_path / "_sessions")
    assert [i.name for i in items] == ["balancing", "static"]
    for it in items:
        assert it.session == (tmp_path / "_sessions" / "pose2sim_demo" / it.name).resolve()
        assert (it.session / "session.toml").is_file() and (it.session / "calibration.toml").is_file()
    marker = items[0].session / "init_joints.csv"
    marker.write_text("frame\n")  # a file a user added to the imported session stays
    again = find_sessions([demo], import_root=tmp_path / "_sessions")
    assert again == items and marker.read_text() == "frame\n"
    with pytest.raises(SessionError, match="import it first"):
        find_sessions([demo])


def test_frame_count_follows_the_range(tmp_path):
    s = make_tiny_session(tmp_path / "s", first=10, count=5)
    assert frame_count(s) == 5
    assert frame_count(s, (11, None)) == 4
    assert frame_count(s, (None, 12)) == 2
    assert frame_count(s, (20, 30)) == 0
    assert frame_count(tmp_path / "nothing") == 0


def test_summary_files_hold_every_report(tmp_path):
    reps = [SessionReport("a", "/s/a", "/o/a", "done", frames=10, tracked=10, seconds=3.0, cpu_seconds=2.5,
                          seconds_per_frame=0.25,
                          humaneva_mm=41.5, offset_corrected_mm=30.0, lost_frames=0),
            SessionReport("b", "/s/b", "/o/b", "failed", error="/s/b: no init_joints.csv"),
            SessionReport("c", "/s/c", "/o/c", "skipped", frames=7, seconds_per_frame=math.nan)]
    csv_path, md_path = write_summary(tmp_path, reps)
    with open(csv_path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert [r["session"] for r in rows] == ["a", "b", "c"]
    assert rows[0]["seconds"] == "3" and rows[0]["cpu_seconds"] == "2.5"
    assert rows[0]["s_per_frame"] == "0.25" and rows[0]["humaneva_mm"] == "41.5" and rows[0]["lost_frames"] == "0"
    assert rows[1]["status"] == "failed" and rows[1]["error"] == "/s/b: no init_joints.csv"
    assert rows[2]["s_per_frame"] == "" and rows[2]["humaneva_mm"] == ""
    md = md_path.read_text()
    assert "1 tracked now, 1 finished earlier (skipped), 1 failed; 17 frames" in md
    assert "**b**: /s/b: no init_joints.csv" in md


def test_a_bad_session_is_a_report_not_an_exception(tmp_path):
    """No init_joints.csv: the task returns a failed report with the one-line error; the log has the rest."""
    sess = make_tiny_session(tmp_path / "s")
    item = BatchItem("s", sess.resolve())
    rep = track_session(item, tmp_path / "out", TrackConfig(budget=100), run_id="r1")
    assert rep.status == "failed" and not rep.ok
    assert "init_joints.csv" in rep.error and "\n" not in rep.error
    log = (tmp_path / "out" / "s" / "track.log").read_text()
    assert "Traceback" in log and "init_joints.csv" in log
    rec = read_status(tmp_path / "out", "s")
    assert rec["status"] == "failed" and rec["attempts"] == 1 and rec["pid"] == os.getpid()
    # the same run id counts attempts (a retried task); a new batch run starts at 1 again
    assert track_session(item, tmp_path / "out", TrackConfig(budget=100), run_id="r1").attempts == 2
    assert track_session(item, tmp_path / "out", TrackConfig(budget=100), run_id="r2").attempts == 1


def test_a_session_track_refuses_fails_with_the_same_message(tmp_path):
    """The preflight of `pfmocap track` runs first: joints in the wrong order fail the init-residual
    gate with the message `pfmocap track` prints, nothing is tracked; --accept passes through."""
    from pfmocap.io.joints import read_joints_csv, write_joints_csv
    from pfmocap.synth import generate, preset

    sess = tmp_path / "s"
    generate(sess, preset("test", frames=2, backgrounds=1))
    init = read_joints_csv(sess / "init_joints.csv")
    write_joints_csv(sess / "init_joints.csv", init.frames, init.positions[:, ::-1])  # head first: wrong order
    res = CliRunner().invoke(main, ["track", str(sess), "-o", str(tmp_path / "track"), "--no-progress"])
    assert res.exit_code == 1 and "--accept init-residual" in res.output, res.output
    item = BatchItem("s", sess.resolve())
    rep = track_session(item, tmp_path / "out", TrackConfig(), run_id="r")
    assert rep.status == "failed" and "--accept init-residual" in rep.error
    assert " ".join(res.output.split()).endswith(rep.error.split(": ", 1)[1]), (res.output, rep.error)
    assert not (tmp_path / "out" / "s" / "joints.csv").exists()
    ok = track_session(item, tmp_path / "out2", TrackConfig(budget=80, masks="groundtruth"),
                       frames=(0, 1), run_id="r", accept=("init-residual",))
    assert ok.status == "done" and ok.frames == 1, ok.error


def test_caches_go_under_the_cache_root_not_into_the_session(tmp_path):
    """--cache DIR: each session's mask cache in DIR/<name>/masks, the session folder untouched."""
    from pfmocap.synth import generate, preset

    sess = tmp_path / "sessions" / "s"
    generate(sess, preset("test", frames=2, backgrounds=1))
    shutil.rmtree(sess / "cache", ignore_errors=True)
    before = sorted(p.relative_to(sess) for p in sess.rglob("*"))
    rep = track_session(BatchItem("s", sess.resolve()), tmp_path / "out", TrackConfig(budget=80),
                        frames=(0, 1), run_id="r", cache_root=tmp_path / "cache")
    assert rep.status == "done" and rep.frames == 1, rep.error
    assert sorted(p.relative_to(sess) for p in sess.rglob("*")) == before
    assert any((tmp_path / "cache" / "s" / "masks").rglob("*.png"))


def test_batch_options_threads_from_the_environment(monkeypatch):
    monkeypatch.setenv("PFMOCAP_THREADS", "3")
    assert BatchOptions().resolved_threads() == 3
    assert BatchOptions(threads=2).resolved_threads() == 2
    monkeypatch.delenv("PFMOCAP_THREADS")
    assert BatchOptions().resolved_threads() == 1
    with pytest.raises(ConfigError):
        BatchOptions(workers=0)


def test_progress_bars_count_sessions_and_frames(monkeypatch, capsys):
    from pfmocap.batch import BatchProgress
    from pfmocap.cli.batch import _Bars

    monkeypatch.setenv("PFMOCAP_PROGRESS", "1")
    bars = _Bars(True)
    p = BatchProgress(sessions_total=3, frames_total=30, sessions_done=1, frames_done=10,
                      finished=[SessionReport("a", "/s/a", "/o/a", "skipped", frames=10)])
    bars(p)
    assert (bars.sessions.total, bars.sessions.n, bars.frames.total, bars.frames.n) == (3, 1, 30, 10)
    p.finished, p.running = [], {"b": 4, "c": 7}  # frames written so far by the running sessions count
    bars(p)
    assert bars.frames.n == 21 and bars.sessions.n == 1
    p.finished = [SessionReport("b", "/s/b", "/o/b", "failed", error="/s/b: no init_joints.csv")]
    p.sessions_done, p.failed, p.frames_done, p.running = 2, 1, 10, {"c": 9}
    bars(p)
    assert bars.sessions.n == 2 and bars.frames.n == 19
    bars.close()
    err = capsys.readouterr().err
    assert "a: skipped (finished earlier)" in err and "b: failed (/s/b: no init_joints.csv)" in err
    monkeypatch.setenv("PFMOCAP_PROGRESS", "0")
    assert not _Bars(True).tty


# ----------------------------------------------------------------------------- on a local Ray
@pytest.fixture(scope="module")
def ray_local():
    """A private local Ray with 2 CPUs, started once for the module (skips if Ray cannot start)."""
    ray = pytest.importorskip("ray")
    from pfmocap.batch.runner import ray_instance

    try:
        ctx = ray_instance(BatchOptions(workers=2, threads=1), threads=1, workers=2)
        workers = ctx.__enter__()
    except Exception as exc:  # noqa: BLE001 - whatever keeps Ray from starting on this machine
        pytest.skip(f"Ray cannot start here: {exc}")
    assert ray.is_initialized() and workers == 2
    yield ray
    ctx.__exit__(None, None, None)
    assert not ray.is_initialized()


@pytest.fixture(scope="module")
def batch_case(tmp_path_factory):
    """Four small sessions, the config file, and the serial `pfmocap track` outputs of each."""
    from pfmocap.synth import generate, preset

    root = tmp_path_factory.mktemp("batch")
    sessions = root / "sessions"
    for k in range(N_SESSIONS):
        generate(sessions / f"s{k}", preset("test", scene="lab", motion="walk", frames=N_FRAMES, fps=30.0,
                                            seed=10 + k, backgrounds=1))
    cfg = root / "small.toml"
    cfg.write_text(CONFIG_TOML)
    serial = root / "serial"
    for k in range(N_SESSIONS):
        res = CliRunner().invoke(main, ["track", str(sessions / f"s{k}"), "-o", str(serial / f"s{k}"),
                                        "--config", str(cfg), "--no-progress"])
        assert res.exit_code == 0, res.output
    return root, sessions, cfg, serial


def assert_same_outputs(a, b):
    for name in COMPARED:
        assert (a / name).read_bytes() == (b / name).read_bytes(), f"{a / name} differs from {b / name}"

    def diag(p):  # every column but the wall-clock seconds
        return [r[:1] + r[2:] for r in csv.reader(open(p / "diagnostics.csv"))]

    assert diag(a) == diag(b)


def test_batch_on_two_workers_equals_serial_track(ray_local, batch_case):
    root, sessions, cfg, serial = batch_case
    res = CliRunner().invoke(main, ["batch", str(sessions), "-o", str(root / "batch"), "--config", str(cfg),
                                    "--workers", "2", "--no-progress"])
    assert res.exit_code == 0, res.output
    assert f"{N_SESSIONS} of {N_SESSIONS} sessions tracked (2 worker(s) x 1 thread(s)" in res.output
    pids = set()
    for k in range(N_SESSIONS):
        assert_same_outputs(root / "batch" / f"s{k}", serial / f"s{k}")
        assert (root / "batch" / f"s{k}" / "track.log").is_file()
        rec = read_status(root / "batch", f"s{k}")
        pids.add(rec["pid"])
        assert rec["threads"] == 1  # numba threads in the worker = the task's one CPU
    assert os.getpid() not in pids  # tracked in Ray workers, not in the driver
    with open(root / "batch" / "summary.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert [r["status"] for r in rows] == ["done"] * N_SESSIONS
    assert all(int(r["frames"]) == N_FRAMES and float(r["humaneva_mm"]) > 0 for r in rows)
    # CPU time of each worker over its session: positive, at most about its wall time x 1 thread
    assert all(0 < float(r["cpu_seconds"]) <= 1.5 * float(r["seconds"]) + 1 for r in rows), rows


def _ray_worker(pid) -> bool:
    import psutil

    try:
        cmd = " ".join(psutil.Process(pid).cmdline())
    except psutil.Error:
        return False
    return pid != os.getpid() and ("default_worker" in cmd or "ray::" in cmd)


def test_a_killed_worker_is_retried_and_resumes(ray_local, batch_case):
    """SIGKILL the worker of s1 mid-session: Ray retries the task, the tracker resumes, outputs equal."""
    from pfmocap.batch import find_sessions, run_batch
    from pfmocap.cli.track import build_config

    root, sessions, cfg, serial = batch_case
    out = root / "killed"
    killed = {}

    def kill_once(p):
        n, pid = p.running.get("s1", 0), p.pids.get("s1")
        # n >= 2: a frame's diagnostics row is appended before its state.npz is replaced, so with
        # n rows the state of frame n - 2 at least is saved (n = 1 may have none: a fresh restart)
        if not killed and 2 <= n < N_FRAMES and pid and _ray_worker(pid):
            os.kill(pid, signal.SIGKILL)
            killed.update(pid=pid, frames=n)

    items = find_sessions([sessions])
    result = run_batch(items, out, build_config(cfg), options=BatchOptions(workers=2, poll_s=0.05),
                       on_progress=kill_once)
    assert killed, "the worker of s1 was never caught mid-session"
    rep = {r.name: r for r in result.reports}
    assert all(r.status == "done" for r in rep.values()), [r.error for r in rep.values()]
    assert rep["s1"].attempts == 2 and rep["s1"].resumed_from is not None
    assert rep["s1"].resumed_from >= killed["frames"] - 1  # rows after the saved state are re-tracked
    assert rep["s1"].tracked == N_FRAMES - rep["s1"].resumed_from
    for k in range(N_SESSIONS):
        assert_same_outputs(out / f"s{k}", serial / f"s{k}")


def test_rerun_skips_finished_resumes_unfinished_reports_failures(ray_local, batch_case, tmp_path):
    from pfmocap.cli.track import build_config
    from pfmocap.io.session import load_session
    from pfmocap.tracking import track

    root, sessions, cfg, serial = batch_case
    out = tmp_path / "rerun"
    out.mkdir()
    shutil.copytree(root / "batch" / "s0", out / "s0")  # finished by an earlier batch
    (out / ".batch").mkdir()
    shutil.copy(root / "batch" / ".batch" / "s0.json", out / ".batch" / "s0.json")
    track(load_session(sessions / "s2"), out / "s2", build_config(cfg), frames=(0, 3), progress=False)  # interrupted
    bad = make_tiny_session(tmp_path / "extra" / "bad")
    (bad / "calibration.toml").write_text("[cam_0\nname = ")  # a broken calibration
    before = (out / "s0" / "joints.csv").stat().st_mtime_ns
    res = CliRunner().invoke(main, ["batch", str(sessions / "s0"), str(sessions / "s2"), str(bad), "-o", str(out),
                                    "--config", str(cfg), "--workers", "2", "--no-progress"])
    assert res.exit_code == 1, res.output
    fail_line = [ln for ln in res.output.splitlines() if ln.startswith("failed: bad:")]
    assert len(fail_line) == 1 and "calibration.toml" in fail_line[0], res.output
    with open(out / "summary.csv", newline="") as fh:
        rows = {r["session"]: r for r in csv.DictReader(fh)}
    assert rows["s0"]["status"] == "skipped" and rows["s0"]["frames"] == str(N_FRAMES)
    assert (out / "s0" / "joints.csv").stat().st_mtime_ns == before  # not touched
    assert rows["s2"]["status"] == "done" and rows["s2"]["resumed_from"] == "3" and rows["s2"]["tracked"] == "3"
    assert rows["bad"]["status"] == "failed" and "calibration.toml" in rows["bad"]["error"]
    assert rows["bad"]["error"] in (out / "summary.md").read_text()
    for k in (0, 2):
        assert_same_outputs(out / f"s{k}", serial / f"s{k}")
    # a finished record with another configuration is not a reason to skip
    item = find_sessions([sessions / "s0"])[0]
    skipped = finished_report(out, item, build_config(cfg), None)
    assert skipped.status == "skipped" and skipped.tracked == 0 and skipped.frames == N_FRAMES
    assert finished_report(out, item, build_config(cfg, budget=81), None) is None
    # nor is one of a session whose inputs changed since (re-synthesized in place: same sizes)
    frame = min((item.session / "frames").rglob("*.png"))
    original = frame.read_bytes()
    changed = bytearray(original)
    changed[len(changed) // 2] ^= 0xFF
    try:
        frame.write_bytes(bytes(changed))
        assert finished_report(out, item, build_config(cfg), None) is None
    finally:  # the sessions are shared by this module's tests
        frame.write_bytes(original)
    assert finished_report(out, item, build_config(cfg), None).status == "skipped"
    assert np.isfinite(float(rows["s2"]["s_per_frame"]))


def test_threads_per_task_are_its_cpu_request(ray_local, batch_case):
    """PFMOCAP_THREADS=2 on 2 CPUs: one task at a time holding both CPUs, numba running 2 threads
    in the worker (even though this Ray was started for 1-thread tasks), the same numbers."""
    from pfmocap.batch import find_sessions, run_batch
    from pfmocap.cli.track import build_config

    root, sessions, cfg, serial = batch_case
    out = root / "threads2"
    free = []

    def watch(p):
        if p.pids.get("s3"):  # the task is in its worker (submitted, not only queued)
            free.append(ray_local.available_resources().get("CPU", 0.0))

    items = find_sessions([sessions / "s3"])
    result = run_batch(items, out, build_config(cfg), frames=(0, 2), options=BatchOptions(threads=2, poll_s=0.05),
                       on_progress=watch)
    assert result.workers == 1 and result.threads == 2
    assert result.reports[0].status == "done", result.reports[0].error
    assert 0.0 in free and 1.0 not in free, free  # the running task holds both CPUs (never one)
    assert read_status(out, "s3")["threads"] == 2
    with open(out / "s3" / "joints.csv") as a, open(serial / "s3" / "joints.csv") as b:
        rows, ref = a.read().splitlines(), b.read().splitlines()
    assert len(rows) == 3 and rows == ref[:3]  # header + the two frames, as the serial 1-thread run
