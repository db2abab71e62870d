"""Shared fixtures: the repository, the command line binary, and running it."""

import os
import subprocess
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]


def _binary() -> Path:
    env = os.environ.get("MMCSIM_BIN")
    if env:
        return Path(env)
    return REPO / "target" / "release" / "mmcsim"


@pytest.fixture(scope="session")
def repo() -> Path:
    return REPO


@pytest.fixture(scope="session")
def cli():
    """Runs the ``mmcsim`` command line (``target/release/mmcsim`` or ``$MMCSIM_BIN``)."""
    exe = _binary()
    if not exe.exists():
        pytest.fail(f"{exe} is missing: build it with `cargo build --release` (or set MMCSIM_BIN)")

    def run(*args, check=True):
        p = subprocess.run([str(exe), *map(str, args)], capture_output=True, text=True)
        if check and p.returncode != 0:
            raise AssertionError(f"mmcsim {' '.join(map(str, args))} failed ({p.returncode}):\n{p.stderr}")
        return p

    return run
