"""Tests import the package in place from python/ (the native module is built there).

Shared helpers live in _shared.py (importable by name from every test folder: tests/ is put
on sys.path here); the fixtures below hand the same things to a test."""
import os
import sys

_TESTS = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(os.path.dirname(_TESTS), "python"))
if _TESTS not in sys.path:
    sys.path.insert(0, _TESTS)

import pytest  # noqa: E402

import _shared  # noqa: E402


@pytest.fixture(scope="session")
def repo_root():
    """The repository (a Path)."""
    return _shared.ROOT


@pytest.fixture(scope="session")
def drumdem_cli():
    """run_cli: ./drumdem with args -> CompletedProcess (returncode, stdout, stderr)."""
    return _shared.run_cli


@pytest.fixture(scope="session")
def tiny_toml():
    """tests/data/tiny.toml (a Path)."""
    return _shared.TINY_TOML


@pytest.fixture
def tiny_config():
    """A factory: the tiny drum as a RunConfig, with optional overrides."""
    from drumdem.config import RunConfig

    return lambda overrides=None: RunConfig.from_file(_shared.TINY_TOML, overrides)


@pytest.fixture(scope="session")
def free_params():
    """A factory: SimParams of grains in free space (no walls, no gravity), then attributes."""
    return _shared.free_params


@pytest.fixture(scope="session")
def inflight_run(tmp_path_factory):
    """A tiny run killed at a checkpoint of its rotating phase (at least 3 samples): the
    folder of a run in flight, as peek and bench --from read it. Read it, never change it
    (copy it first)."""
    import subprocess

    out = tmp_path_factory.mktemp("inflight") / "run"
    proc = subprocess.Popen([_shared.DRUMDEM, "run", str(_shared.TINY_TOML), "--out", str(out), "--quiet",
                             "--set", "output.checkpoint_interval=0.5"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    meta = _shared.kill_at_checkpoint(proc, out, min_chunk=3)
    assert meta, "the tiny run finished before a rotating-phase checkpoint could be killed"
    return out
