"""Fixtures: the repository, the real CLI binary (built by `cargo build --release`), a
temporary folder. The CLI is required: agreement with it is what these tests check."""

import os
import pathlib
import subprocess

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]
SAMPLE = ROOT / "data" / "sample-rig-log.csv"


def cli_path() -> pathlib.Path:
    p = pathlib.Path(os.environ.get("DOCKCAL_BIN", ROOT / "target" / "release" / "dockcal"))
    if not p.is_file():
        raise RuntimeError(f"the dockcal binary {p} is missing: run `cargo build --release` "
                           "at the repository's root or set DOCKCAL_BIN")
    return p


def run_cli(*args, check=True, cwd=None):
    """Runs the real binary; returns the CompletedProcess (text)."""
    r = subprocess.run([str(cli_path()), *map(str, args)], capture_output=True, text=True, cwd=cwd)
    if check and r.returncode != 0:
        raise AssertionError(f"dockcal {' '.join(map(str, args))}: exit {r.returncode}\n{r.stderr}")
    return r


def before_provenance(text: str) -> str:
    """A result file's text up to its `provenance` key (which names the run, the command
    and the time, so differs between any two runs)."""
    i = text.index('"provenance"')
    return text[:i]


@pytest.fixture
def sample():
    return SAMPLE
