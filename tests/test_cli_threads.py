"""PFMOCAP_THREADS / --threads is honoured by every command: the CLI configures numba once."""

import os

import numba
import pytest
from click.testing import CliRunner

from pfmocap.cli import main


@pytest.fixture
def restore_threads():
    n = numba.get_num_threads()
    yield
    numba.set_num_threads(n)


@pytest.mark.parametrize("how", ["env", "option"])
def test_threads_set_before_any_subcommand(restore_threads, how, monkeypatch):
    monkeypatch.delenv("PFMOCAP_THREADS", raising=False)
    numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)
    args, env = (["calib", "--help"], {"PFMOCAP_THREADS": "1"}) if how == "env" else \
        (["--threads", "1", "calib", "--help"], {})
    res = CliRunner().invoke(main, args, env=env)
    assert res.exit_code == 0, res.output
    assert numba.get_num_threads() == 1


def test_threads_must_be_positive():
    res = CliRunner().invoke(main, ["--threads", "0", "calib", "--help"])
    assert res.exit_code == 2 and "threads" in res.output.lower()


def test_wait_policy_short_spin_unless_the_user_chose(monkeypatch):
    from pfmocap._threads import default_wait_policy

    monkeypatch.delenv("OMP_WAIT_POLICY", raising=False)
    monkeypatch.delenv("GOMP_SPINCOUNT", raising=False)
    assert default_wait_policy() == "GOMP_SPINCOUNT=10000"
    assert os.environ["GOMP_SPINCOUNT"] == "10000" and "OMP_WAIT_POLICY" not in os.environ
    monkeypatch.setenv("GOMP_SPINCOUNT", "500")  # the user's spin count is kept
    assert default_wait_policy() is None and os.environ["GOMP_SPINCOUNT"] == "500"
    monkeypatch.delenv("GOMP_SPINCOUNT")
    monkeypatch.setenv("OMP_WAIT_POLICY", "PASSIVE")  # the user's policy is kept
    assert default_wait_policy() is None
    assert os.environ["OMP_WAIT_POLICY"] == "PASSIVE" and "GOMP_SPINCOUNT" not in os.environ
