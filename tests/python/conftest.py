"""Shared fixtures of the Python package's tests: the repository, the demo recording, and the
`odocal` command the results are compared with (ODOCAL_CLI, else the wheel's own command)."""

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
DEMO = ROOT / "fixtures" / "demo" / "session.mcap"


def cli_path() -> str:
    env = os.environ.get("ODOCAL_CLI")
    if env:
        return env
    exe = Path(sys.executable).parent / "odocal"
    if exe.exists():
        return str(exe)
    found = shutil.which("odocal")
    assert found, "no odocal command: install the package (pip install .) or set ODOCAL_CLI"
    return found


def run_cli(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    p = subprocess.run([cli_path(), *map(str, args)], capture_output=True, text=True)
    if check and p.returncode not in (0, 3):
        raise AssertionError(f"odocal {' '.join(map(str, args))} exited {p.returncode}: {p.stderr}")
    return p


def cli_json(*args: str):
    return json.loads(run_cli(*args, "--json").stdout)


@pytest.fixture(scope="session")
def demo() -> Path:
    return DEMO


@pytest.fixture(scope="session")
def small_session(tmp_path_factory) -> Path:
    """A short simulated session (4 back-and-forth runs, 2+2 squares), written by the CLI."""
    out = tmp_path_factory.mktemp("sim") / "small.mcap"
    run_cli("simulate", "--out", out, "--seed", "7", "--back-and-forth", "4", "--squares", "2")
    return out
