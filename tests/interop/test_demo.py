"""The demo (the README's first command) end to end on a short setting, and every artefact it
writes read by tools we did not write: each flight decoded by `mcap-ros2-support`, the Rerun
recording accepted by `rerun rrd verify`, the HTML report rendered by headless Chromium."""

import os
import shutil
import subprocess
from pathlib import Path

import pytest

from conftest import ROOT
from test_flightlog import TOPICS, python_messages
from test_report import CHROMIUM, chromium


@pytest.mark.skipif(CHROMIUM is None, reason="chromium not installed (scripts/test.sh installs it)")
def test_the_demo_writes_what_it_says(tmp_path):
    out = tmp_path / "demo"
    env = dict(os.environ, CBL_DEMO_OUT=str(out), CBL_DEMO_QUICK="1")
    proc = subprocess.run(
        [str(ROOT / "scripts" / "demo.sh")], env=env, capture_output=True, text=True, timeout=1200
    )
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    for step in ["== 0.", "== 1.", "== 2.", "== 3.", "== 3b.", "== 4.", "== 4b.", "== 4c.", "== 4d.", "== 5.", "== 6.",
                 "== 7.", "== 8.", "== 9.", "== done"]:
        assert step in proc.stdout, step
    # The A/B table of v1 against v2, and the study's table with a failure in it.
    assert "B − A" in proc.stdout
    assert "paper.toml" in proc.stdout and "tuned.toml" in proc.stdout
    assert "smooth.toml" in proc.stdout
    # What smooth.toml changes against tuned.toml, read from the two files.
    assert "shaping.lead_s" in proc.stdout and "observer.enabled" in proc.stdout

    flights = ["flight-v1.mcap", "flight-v1.replay-v2.mcap", "flight-v1.dtheta3.mcap",
               "flight-v1.refly-v2.mcap", "recovered.mcap"]
    for name in flights:
        messages = python_messages(out / name)
        assert messages, name
        assert {topic for topic, *_ in messages} <= set(TOPICS), name
    # The live flight over ROS 2 (where a network namespace can be made) and its v2 shadow.
    if os.geteuid() == 0 and shutil.which("ip"):
        assert "shadow     nothing sent" in proc.stdout
        assert {t for t, *_ in python_messages(out / "live.mcap")} <= set(TOPICS)
        shadow = {t for t, *_ in python_messages(out / "live-shadow-v3.mcap")}
        assert "/cbl/flown_command" in shadow and shadow <= set(TOPICS) | {"/cbl/flown_command"}
        assert "decisions paired with a flown command" in proc.stdout
    else:
        assert "skipped: a network namespace" in proc.stdout
    study = sorted((out / "study").rglob("*.mcap"))
    assert len(study) == 6
    for path in study:
        assert python_messages(path), path

    rerun = ROOT / ".venv" / "bin" / "rerun"
    verify = subprocess.run([str(rerun), "rrd", "verify", str(out / "flight-v1.rrd")],
                            capture_output=True, text=True, env=dict(os.environ, CI="1"))
    assert verify.returncode == 0, verify.stderr

    assert len(list((out / "plots").glob("*.png"))) >= 5
    dom = chromium(tmp_path, "--dump-dom", (out / "report.html").as_uri())
    assert dom.returncode == 0 and "A/B report" in dom.stdout and "Failure windows" in dom.stdout

    # Steps 1-3 ran on the first part of the build: cbl without default features.
    lite = Path(os.environ.get("CARGO_TARGET_DIR", ROOT / "target")) / "release" / "cbl-lite"
    full = lite.with_name("cbl")
    check_the_build_without_default_features(lite, full, tmp_path)


def check_the_build_without_default_features(lite, full, tmp_path):
    """cbl --no-default-features: the recorder and the pilot, no polars, no Rerun SDK; what it
    leaves out is named with the feature it needs, before anything runs."""
    help_text = subprocess.run([lite, "--help"], capture_output=True, text=True).stdout
    for command in ["sim", "fly", "replay", "refly", "predict", "info", "recover"]:
        assert f"  {command} " in help_text, command
    for command in ["analyze", "rerun", "report", "batch"]:
        assert f"  {command} " not in help_text, command
    assert "cargo build --release` builds every command" in help_text
    for command, feature in [("analyze", "analysis"), ("mine", "analysis"), ("rerun", "rerun")]:
        proc = subprocess.run([lite, command, "x.mcap"], capture_output=True, text=True)
        assert proc.returncode == 1, proc
        assert f"built without the `{feature}` feature" in proc.stderr, proc.stderr
        assert len(proc.stderr.splitlines()) == 1, proc.stderr
    typo = subprocess.run([lite, "anlyze"], capture_output=True, text=True)
    assert typo.returncode == 2 and "unrecognized subcommand 'anlyze'" in typo.stderr
    flight = tmp_path / "lite.mcap"
    for extra in (["--rerun"], ["--rerun-serve", "127.0.0.1:0"]):
        proc = subprocess.run([lite, "fly", "--duration", "1", "-o", flight, *extra],
                              capture_output=True, text=True)
        assert proc.returncode == 1 and "without the `rerun` feature" in proc.stderr, proc.stderr
        assert not flight.exists(), "refused before the flight"
    proc = subprocess.run([lite, "fly", "--duration", "1", "-o", flight], capture_output=True,
                          text=True)
    assert proc.returncode == 0, proc.stderr
    assert {t for t, *_ in python_messages(flight)} <= set(TOPICS)
    # Either build records the same bytes.
    other = tmp_path / "full.mcap"
    subprocess.run([full, "fly", "--duration", "1", "-o", other], capture_output=True, check=True)
    assert flight.read_bytes() == other.read_bytes()
