"""Shared helpers of the package's tests: the vservo CLI built beside the package (for the
bit-for-bit comparisons) and the repository root."""

import json
import os
import pathlib
import subprocess

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[3]


def cli_path() -> pathlib.Path:
    """The CLI binary: $VSERVO_BIN, else the test build's target/debug/vservo."""
    env = os.environ.get("VSERVO_BIN")
    if env:
        return pathlib.Path(env)
    target = pathlib.Path(os.environ.get("CARGO_TARGET_DIR", ROOT / "target"))
    return target / "debug" / "vservo"


@pytest.fixture(scope="session")
def cli():
    """Runs `vservo ARGS --json` and returns the parsed output."""
    exe = cli_path()
    if not exe.is_file():
        pytest.fail(f"{exe}: the vservo CLI is not built (cargo build -p vservo, or set VSERVO_BIN)")

    def call(*args):
        out = subprocess.run([str(exe), *args], check=True, capture_output=True, text=True)
        return json.loads(out.stdout)

    return call
