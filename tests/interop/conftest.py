"""Shared fixtures: the cbl binary, the sample flight, a scratch directory."""

import json
import os
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="session")
def cbl_bin() -> Path:
    target = Path(os.environ.get("CARGO_TARGET_DIR", ROOT / "target"))
    # Absolute: some tests run it from another directory (a Slurm job's --chdir).
    path = Path(os.environ.get("CBL_BIN", target / "release" / "cbl")).absolute()
    if not path.exists():
        pytest.fail(f"{path} not found: build with `cargo build --release` or set CBL_BIN")
    return path


@pytest.fixture(scope="session")
def sample_flight() -> Path:
    return ROOT / "samples" / "flights" / "synthetic.mcap"


def run_cbl(cbl_bin: Path, *args, check_codes=(0,)) -> subprocess.CompletedProcess:
    """Runs cbl; fails the test on an unexpected exit code, showing stderr."""
    proc = subprocess.run([str(cbl_bin), *map(str, args)], capture_output=True, text=True)
    assert proc.returncode in check_codes, f"cbl {' '.join(map(str, args))}: {proc.stderr}"
    return proc


def cbl_messages(cbl_bin: Path, path: Path) -> list:
    """Every message of a flight as `cbl cat --json` decodes it."""
    proc = run_cbl(cbl_bin, "cat", path, "--json")
    return [json.loads(line) for line in proc.stdout.splitlines()]


# The slowest modules first, so that with several workers (scripts/test.sh runs pytest-xdist)
# the long tests start at once and the short ones fill in around them.
SLOW_FIRST = ["test_emulated_cpus.py", "test_demo.py", "test_live_view.py", "test_slurm.py",
              "test_ros2_peer.py"]


def pytest_collection_modifyitems(items):
    def rank(item):
        name = Path(str(item.fspath)).name
        return SLOW_FIRST.index(name) if name in SLOW_FIRST else len(SLOW_FIRST)
    items.sort(key=rank)


def assert_lands(report: dict, err: str) -> None:
    """The driver got the land once or twice per attempt `cbl` made (a writer's first message
    is written twice; an attempt not acknowledged in time is sent again), as its stderr says."""
    import re
    found = re.search(r"acknowledged by the driver \(attempt (\d+)\)", err)
    assert found, err
    assert 1 <= report["lands"] <= int(found.group(1)) + 1, (report["lands"], err)
