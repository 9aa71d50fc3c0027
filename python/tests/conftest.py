"""Shared fixtures: the workspace root and the ``csa`` binary the tests compare against."""

import os
import pathlib

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]


@pytest.fixture(scope="session")
def root() -> pathlib.Path:
    return ROOT


@pytest.fixture(scope="session")
def csa_bin() -> str:
    """The workspace's ``csa`` binary: ``CSA_BIN`` (``cargo xtask test`` sets it to the test
    build's), else ``target/debug/csa``. Missing, the tests that need it fail, not skip."""
    path = os.environ.get("CSA_BIN") or str(ROOT / "target" / "debug" / "csa")
    if not os.access(path, os.X_OK):
        pytest.fail(f"no csa binary at {path}: build it (cargo build -p csa) or set CSA_BIN")
    return path
