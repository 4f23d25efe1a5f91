"""The command line's error boundary: one line per input / environment error, exit codes,
``--debug`` tracebacks, 130 on Ctrl-C, progress bars only on a terminal."""

from __future__ import annotations

import errno
import tomllib

import click
import cv2
import numpy as np
import pytest
from click.testing import CliRunner

from pfmocap.cli import EXIT_INTERNAL, EXIT_INTERRUPTED, describe_error, main
from pfmocap.errors import CacheError, ConfigError, OutputError, SessionError


def _tomlerr():
    try:
        tomllib.loads("a = = 1")
    except tomllib.TOMLDecodeError as exc:
        return exc


def _cv2err():
    try:
        cv2.cvtColor(np.zeros((2, 2, 5), np.uint8), cv2.COLOR_BGR2GRAY)
    except cv2.error as exc:
        return exc


@pytest.mark.parametrize("exc, snippet", [
    (SessionError("bad thing", "/x/session.toml"), "/x/session.toml: bad thing"),
    (ConfigError("c.toml: unknown key"), "c.toml: unknown key"),
    (CacheError("/c: stale"), "/c: stale"),
    (OutputError("/o: not writable"), "/o: not writable"),
    (PermissionError(errno.EACCES, "Permission denied", "/ro/out"), "/ro/out: Permission denied"),
    (FileNotFoundError(errno.ENOENT, "No such file or directory", "/a", None, "/b"), "/a -> /b: No such file"),
    (OSError(errno.ENOSPC, "No space left on device"), "No space left on device"),
    (b"\xff".decode("utf-8", "strict") if False else UnicodeDecodeError("utf-8", b"\xff", 0, 1, "invalid start byte"),
     "not UTF-8 text (invalid start byte at byte 0)"),
    (_tomlerr(), "invalid TOML"),
    (_cv2err(), "OpenCV could not process an image"),
    (MemoryError(), "out of memory"),
])
def test_describe_error_is_one_line(exc, snippet):
    msg = describe_error(exc)
    assert msg is not None and snippet in msg and "\n" not in msg


def test_a_bug_is_not_described():
    assert describe_error(RuntimeError("boom")) is None
    assert describe_error(KeyError("k")) is None


def _raising(exc):
    @click.command()
    def cmd():
        raise exc

    return cmd


@pytest.fixture
def boom(monkeypatch):
    """Register a throw-away subcommand ``boom`` raising the exception given to it."""
    from pfmocap import cli

    def install(exc):
        monkeypatch.setitem(cli.SUBCOMMANDS, "boom", ("tests_boom:cmd", "raises"))
        import sys
        import types

        mod = types.ModuleType("tests_boom")
        mod.cmd = _raising(exc)
        monkeypatch.setitem(sys.modules, "tests_boom", mod)
        main._lazy = cli.SUBCOMMANDS
    return install


@pytest.mark.parametrize("exc, code, snippet", [
    (SessionError("frames/c1: missing", "/s"), 1, "Error: /s: frames/c1: missing"),
    (PermissionError(errno.EACCES, "Permission denied", "/ro/x"), 1, "Error: /ro/x: Permission denied"),
    (UnicodeDecodeError("utf-8", b"\xff", 0, 1, "invalid start byte"), 1, "not UTF-8"),
    (KeyboardInterrupt(), EXIT_INTERRUPTED, "interrupted"),
    (RuntimeError("boom"), EXIT_INTERNAL, "internal error RuntimeError: boom"),
    (ZeroDivisionError("division by zero"), EXIT_INTERNAL, "--debug"),
])
def test_boundary_exit_codes_and_one_line(boom, exc, code, snippet):
    boom(exc)
    res = CliRunner().invoke(main, ["boom"])
    assert res.exit_code == code, res.output
    assert snippet in res.output and "Traceback" not in res.output
    assert len(res.output.strip().splitlines()) == 1
    assert res.exception is None or isinstance(res.exception, SystemExit)


@pytest.mark.parametrize("exc", [RuntimeError("boom"), SessionError("bad", "/s")])
def test_debug_shows_the_traceback(boom, exc):
    boom(exc)
    res = CliRunner().invoke(main, ["--debug", "boom"])
    assert res.exit_code != 0
    assert isinstance(res.exception, type(exc))  # re-raised: the traceback reaches the user


def test_debug_interrupt_prints_the_traceback_and_exits_130(boom):
    boom(KeyboardInterrupt())
    res = CliRunner().invoke(main, ["--debug", "boom"])
    assert res.exit_code == EXIT_INTERRUPTED and "Traceback" in res.output


def test_debug_by_environment(boom, monkeypatch):
    boom(RuntimeError("boom"))
    monkeypatch.setenv("PFMOCAP_DEBUG", "1")
    res = CliRunner().invoke(main, ["boom"])
    assert isinstance(res.exception, RuntimeError)


def test_usage_errors_keep_click_exit_2():
    res = CliRunner().invoke(main, ["track"])
    assert res.exit_code == 2 and "Traceback" not in res.output


@pytest.mark.parametrize("env, tty, shown", [("", False, False), ("", True, True), ("1", False, True),
                                             ("0", True, False)])
def test_progress_only_on_a_terminal(monkeypatch, env, tty, shown):
    import sys

    from pfmocap._progress import progress_bar, show_progress

    monkeypatch.setenv("PFMOCAP_PROGRESS", env)
    monkeypatch.setattr(sys.stderr, "isatty", lambda: tty, raising=False)
    assert show_progress() is shown
    assert show_progress(False) is False
    bar = progress_bar(range(3), desc="x")
    assert bar.disable is (not shown)
    bar.close()
