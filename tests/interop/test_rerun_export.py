"""`cbl rerun` writes recordings that Rerun's own CLI (the pinned rerun-sdk) verifies, with one
image per recorded frame, one CBL overlay per processed frame of each run, and the failure
entries of a flight that crashed."""

import re
from collections import Counter
from pathlib import Path

from conftest import run_cbl
from test_flightlog import IMAGE_TOPIC, python_messages, rerun

SIM = Path(__file__).resolve().parents[2] / "samples" / "flights" / "sim-v1.mcap"
FIXTURES = Path(__file__).resolve().parents[2] / "pilot" / "tests" / "fixtures"


def rows_by_entity(rrd: Path) -> Counter:
    printed = rerun("rrd", "print", "-v", rrd)
    assert printed.returncode == 0, printed.stderr
    rows = Counter()
    for line in printed.stdout.splitlines():
        m = re.search(r" with (\d+) rows .*? - (/\S+) - ", line)
        if m:
            rows[m.group(2)] += int(m.group(1))
    return rows


def test_the_recording_verifies_and_holds_what_the_flight_holds(cbl_bin, tmp_path):
    replay = tmp_path / "narrow.mcap"
    run_cbl(cbl_bin, "replay", SIM, "--reuse-estimates", "--set", "delta_theta_deg=2", "-o", replay)
    rrd = tmp_path / "flight.rrd"
    proc = run_cbl(cbl_bin, "rerun", SIM, replay, "--save", rrd)
    assert "open it with" in proc.stderr
    verify = rerun("rrd", "verify", rrd)
    assert verify.returncode == 0, verify.stderr + verify.stdout
    rows = rows_by_entity(rrd)
    messages = python_messages(SIM)
    counts = Counter(t for t, *_ in messages)
    assert rows["/camera/image"] == counts[IMAGE_TOPIC]
    assert rows["/camera/image/cbl/sim-v1"] == counts["/cbl/estimate"]
    assert rows["/camera/image/cbl/narrow"] == counts["/cbl/estimate"]
    assert rows["/camera/image/cbl/truth"] > 0
    # One scalar per processed frame, plus the series' static style row.
    assert rows["/plots/theta/sim-v1"] == counts["/cbl/estimate"] + 1
    assert rows["/plots/theta/narrow"] == counts["/cbl/estimate"] + 1
    assert rows["/log/events"] > 0 and rows["/log/commands"] > 0


def test_a_crash_is_marked(cbl_bin, tmp_path):
    flight = tmp_path / "crash.mcap"
    run_cbl(
        cbl_bin, "fly", "--angle-model", FIXTURES / "angle_tiny.onnx",
        "--distance-model", FIXTURES / "distance_tiny.onnx", "--wind", "0.5",
        "--duration", "30", "-o", flight,
    )
    analysis = run_cbl(cbl_bin, "analyze", flight, "--json")
    assert '"crash"' in analysis.stdout, "the tiny models fly into a wall"
    rrd = tmp_path / "crash.rrd"
    proc = run_cbl(cbl_bin, "rerun", flight, "--save", rrd, "--failures-only", "--context", "0")
    failures = int(re.search(r"(\d+) failure windows", proc.stderr).group(1))
    assert failures >= 1
    assert rerun("rrd", "verify", rrd).returncode == 0
    rows = rows_by_entity(rrd)
    assert 0 < rows["/camera/image"] < Counter(t for t, *_ in python_messages(flight))[IMAGE_TOPIC]
