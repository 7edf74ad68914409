"""Shared helpers of the bc3 Python package's tests (run by scripts/test.sh in its venv)."""

import pathlib

import pytest

REPO = pathlib.Path(__file__).resolve().parents[2]
QUICK_SAC = REPO / "configs" / "quick" / "sac-pendulum.toml"


@pytest.fixture
def out(tmp_path):
    """A fresh parent directory for run directories."""
    return tmp_path / "runs"
