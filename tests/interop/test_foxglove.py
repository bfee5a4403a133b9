"""Our flights read by Foxglove's own TypeScript decoders (@mcap/core, @foxglove/rosmsg,
@foxglove/rosmsg2-serialization; tests/interop/foxglove/, installed by scripts/test.sh with
`npm ci`): every channel of every sample decodes; `cbl annotate` adds the CBL as
foxglove_msgs/msg/ImageAnnotations that Foxglove decodes, stamped with each frame's capture,
drawn from the vanishing point down; and the copy keeps every other message byte for byte, so
it replays as the flight does."""

import json
import math
import shutil
import subprocess
from collections import Counter
from pathlib import Path

import pytest

from conftest import cbl_messages, run_cbl
from test_flightlog import python_messages

HERE = Path(__file__).resolve().parent
FOXGLOVE = HERE / "foxglove"
SAMPLES = HERE.parents[1] / "samples" / "flights"


def raw(path: Path) -> list:
    """(topic, log time, sequence, bytes) of every message, in file order (Python `mcap`)."""
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        return [(c.topic, m.log_time, m.sequence, m.data)
                for _, c, m in make_reader(f).iter_messages(log_time_order=False)]


def foxglove(path: Path, *dump: str) -> dict:
    if shutil.which("node") is None or not (FOXGLOVE / "node_modules").is_dir():
        pytest.fail("Node.js and tests/interop/foxglove/node_modules are needed "
                    "(scripts/test.sh runs `npm ci` there)")
    args = ["node", str(FOXGLOVE / "decode.mjs"), str(path)]
    for topic in dump:
        args += ["--dump", topic]
    proc = subprocess.run(args, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout)


@pytest.mark.parametrize("name", ["sim-v1.mcap", "clean.mcap", "crash.mcap", "synthetic.mcap"])
def test_every_channel_decodes_with_foxgloves_decoders(name):
    path = SAMPLES / name
    decoded = foxglove(path)
    assert decoded["counts"] == dict(Counter(t for t, *_ in python_messages(path)))


def test_annotate_adds_the_cbl_for_foxglove_and_keeps_the_rest(cbl_bin, tmp_path):
    source = SAMPLES / "sim-v1.mcap"
    out = tmp_path / "sim.foxglove.mcap"
    summary = json.loads(run_cbl(cbl_bin, "annotate", source, "-o", out, "--json").stdout)
    messages = python_messages(source)
    estimates = {m.frame_seq: m for t, _, _, _, m in messages if t == "/cbl/estimate"}
    decisions = [m for t, _, _, _, m in messages if t == "/cbl/command"
                 and m.header.frame_id != "ground_station"]
    assert summary["annotations"] == len(decisions) == len(estimates) > 0
    # What it costs: a few hundred bytes per decision, against the frames' kilobytes.
    assert summary["annotation_bytes"] / summary["annotations"] < 600
    assert summary["annotation_bytes"] < 0.05 * summary["input_bytes"]

    decoded = foxglove(out, "/cbl/image_annotations")
    counts = decoded["counts"]
    assert decoded["schemas"]["/cbl/image_annotations"] == "foxglove_msgs/msg/ImageAnnotations"
    assert counts.pop("/cbl/image_annotations") == len(decisions)
    assert counts == dict(Counter(t for t, *_ in messages))
    width, height = 320, 180
    for drawn, decision in zip(decoded["messages"]["/cbl/image_annotations"], decisions):
        e = estimates[decision.frame_seq]
        stamp = {"sec": e.header.stamp.sec, "nanosec": e.header.stamp.nanosec}
        guides, line = drawn["points"]
        assert guides["type"] == line["type"] == 4  # LINE_LIST
        assert line["timestamp"] == stamp and drawn["texts"][0]["timestamp"] == stamp
        d = e.distance if e.distance_evaluated else 0.5
        top, bottom = line["points"]
        assert math.isclose(top["x"], d * width) and top["y"] == height / 2
        assert bottom["y"] == height
        # θ as docs/CONVENTIONS.md defines it: atan2(Δv up, −Δu) from the bottom end up.
        theta = math.atan2(bottom["y"] - top["y"], -(top["x"] - bottom["x"]))
        assert math.isclose(theta, e.angle_rad, abs_tol=1e-9), (theta, e.angle_rad)
        assert drawn["texts"][0]["text"].startswith(f"θ {math.degrees(e.angle_rad):.1f}°")

    # Every other message byte for byte, and the copy replays as the flight does.
    assert [m for m in raw(out) if m[0] != "/cbl/image_annotations"] == raw(source)
    a, b = tmp_path / "a.mcap", tmp_path / "b.mcap"
    run_cbl(cbl_bin, "replay", source, "--reuse-estimates", "-o", a)
    run_cbl(cbl_bin, "replay", out, "--reuse-estimates", "-o", b)
    assert cbl_messages(cbl_bin, a) == cbl_messages(cbl_bin, b)
    # A second annotation is refused in one line.
    again = run_cbl(cbl_bin, "annotate", out, "-o", tmp_path / "again.mcap", check_codes=(1,))
    assert "already has /cbl/image_annotations" in again.stderr
    assert len(again.stderr.strip().splitlines()) == 1
