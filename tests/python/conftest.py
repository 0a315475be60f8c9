"""Shared fixtures for the Python cross-checks: the synth binary and temporary datasets."""

import os
import pathlib
import subprocess

import pytest

REPO = pathlib.Path(__file__).resolve().parents[2]


def synth_bin() -> str:
    """The synth binary: $SYNTH_BIN, else the newest of target/{release,debug}/synth."""
    explicit = os.environ.get("SYNTH_BIN")
    if explicit:
        return explicit
    candidates = [REPO / "target" / p / "synth" for p in ("release", "debug")]
    existing = [c for c in candidates if c.exists()]
    if not existing:
        pytest.fail("no synth binary: build with `cargo build` or set SYNTH_BIN")
    return str(max(existing, key=lambda c: c.stat().st_mtime))


@pytest.fixture(scope="session")
def synth():
    """Runs synth with arguments, failing the test on a non-zero exit."""

    def run(*args, check=True):
        result = subprocess.run(
            [synth_bin(), *map(str, args)],
            capture_output=True,
            text=True,
            env={**os.environ, "NODEVICE_SELECT": "1"},
        )
        if check and result.returncode != 0:
            pytest.fail(f"synth {' '.join(map(str, args))} failed:\n{result.stderr}")
        return result

    return run
